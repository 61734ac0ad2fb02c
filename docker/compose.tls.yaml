# Override: mutual TLS between the services (docs/deploy.md, "Internal TLS"). Every internal
# link is TLS with a client certificate of the development CA; the model server admits Ingest
# only from the reconstruction and the model servers (handoffs) and the rest only from the
# gateway; the reconstruction admits only the gateway; the health probes present the healthcheck
# certificate.
#
#   docker/make-dev-certs.sh            # docker/secrets/tls/<service>/{tls.crt,tls.key,ca.crt}
#   docker compose -f docker/compose.yaml -f docker/compose.tls.yaml up --build
#   docker compose -f docker/compose.yaml -f docker/compose.cpu.yaml \
#     -f docker/compose.tls.yaml -f docker/compose.cpu-tls.yaml up --build   # no GPU
#
# Certificates are bind-mounted as directories, so a renewal (run make-dev-certs.sh again) is
# seen inside the containers and taken within SLAMCAST_TLS_RELOAD_INTERVAL, without a restart.
# The public endpoint of the gateway stays as in compose.yaml.

x-model-server-client: &model-server-client
  SLAMCAST_TLS_RELOAD_INTERVAL: 30s
  SLAMCAST_MODEL_SERVER_TLS_CA: /etc/slamcast/internal-tls/ca.crt
  SLAMCAST_MODEL_SERVER_TLS_CERT: /etc/slamcast/internal-tls/tls.crt
  SLAMCAST_MODEL_SERVER_TLS_KEY: /etc/slamcast/internal-tls/tls.key

x-server: &server
  SLAMCAST_TLS_CERT: /etc/slamcast/internal-tls/tls.crt
  SLAMCAST_TLS_KEY: /etc/slamcast/internal-tls/tls.key
  SLAMCAST_TLS_CLIENT_CA: /etc/slamcast/internal-tls/ca.crt

services:
  gateway:
    environment:
      <<: *model-server-client
      SLAMCAST_RECONSTRUCTION_TLS_CA: /etc/slamcast/internal-tls/ca.crt
      SLAMCAST_RECONSTRUCTION_TLS_CERT: /etc/slamcast/internal-tls/tls.crt
      SLAMCAST_RECONSTRUCTION_TLS_KEY: /etc/slamcast/internal-tls/tls.key
    volumes:
      - ./secrets/tls/gateway:/etc/slamcast/internal-tls:ro

  model-server:
    environment:
      <<: *server
      SLAMCAST_TLS_RELOAD_INTERVAL: 30s
      SLAMCAST_TLS_CLIENT_ALLOW: slamcast.v1.Ingest=dns:reconstruction,slamcast.v1.Ingest=dns:model-server,dns:gateway
      SLAMCAST_PEER_TLS_CA: /etc/slamcast/internal-tls/ca.crt
      SLAMCAST_PEER_TLS_CERT: /etc/slamcast/internal-tls/tls.crt
      SLAMCAST_PEER_TLS_KEY: /etc/slamcast/internal-tls/tls.key
    volumes:
      - ./secrets/tls/model-server:/etc/slamcast/internal-tls:ro
      - ./secrets/tls/healthcheck:/etc/slamcast/healthcheck-tls:ro
    healthcheck:
      test: [CMD, slamcast-healthcheck, --address, "127.0.0.1:50052", --tls-server-name, model-server,
             --tls, --tls-ca, /etc/slamcast/healthcheck-tls/ca.crt,
             --tls-cert, /etc/slamcast/healthcheck-tls/tls.crt, --tls-key, /etc/slamcast/healthcheck-tls/tls.key]

  reconstruction:
    environment:
      <<: [*server, *model-server-client]
      SLAMCAST_TLS_CLIENT_ALLOW: dns:gateway
    volumes:
      - ./secrets/tls/reconstruction:/etc/slamcast/internal-tls:ro
      - ./secrets/tls/healthcheck:/etc/slamcast/healthcheck-tls:ro
    healthcheck:
      test: [CMD, slamcast-healthcheck, --address, "127.0.0.1:50053", --tls-server-name, reconstruction,
             --tls, --tls-ca, /etc/slamcast/healthcheck-tls/ca.crt,
             --tls-cert, /etc/slamcast/healthcheck-tls/tls.crt, --tls-key, /etc/slamcast/healthcheck-tls/tls.key]
