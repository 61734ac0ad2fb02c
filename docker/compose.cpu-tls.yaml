# Override: docker/compose.tls.yaml for the CPU reconstruction of docker/compose.cpu.yaml (the
# service that answers as `reconstruction`). Use after both:
#
#   docker compose -f docker/compose.yaml -f docker/compose.cpu.yaml \
#     -f docker/compose.tls.yaml -f docker/compose.cpu-tls.yaml up --build
services:
  reconstruction-cpu:
    environment:
      SLAMCAST_TLS_CERT: /etc/slamcast/internal-tls/tls.crt
      SLAMCAST_TLS_KEY: /etc/slamcast/internal-tls/tls.key
      SLAMCAST_TLS_CLIENT_CA: /etc/slamcast/internal-tls/ca.crt
      SLAMCAST_TLS_CLIENT_ALLOW: dns:gateway
      SLAMCAST_TLS_RELOAD_INTERVAL: 30s
      SLAMCAST_MODEL_SERVER_TLS_CA: /etc/slamcast/internal-tls/ca.crt
      SLAMCAST_MODEL_SERVER_TLS_CERT: /etc/slamcast/internal-tls/tls.crt
      SLAMCAST_MODEL_SERVER_TLS_KEY: /etc/slamcast/internal-tls/tls.key
    volumes:
      - ./secrets/tls/reconstruction:/etc/slamcast/internal-tls:ro
      - ./secrets/tls/healthcheck:/etc/slamcast/healthcheck-tls:ro
    healthcheck:
      test: [CMD, slamcast-healthcheck, --address, "127.0.0.1:50053", --tls-server-name, reconstruction,
             --tls, --tls-ca, /etc/slamcast/healthcheck-tls/ca.crt,
             --tls-cert, /etc/slamcast/healthcheck-tls/tls.crt, --tls-key, /etc/slamcast/healthcheck-tls/tls.key]
