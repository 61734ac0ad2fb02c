# slamcast on one machine: gateway, model server, reconstruction service (GPU),
# Prometheus and Grafana.
#
#   docker compose -f docker/compose.yaml up --build
#   docker compose -f docker/compose.yaml -f docker/compose.cpu.yaml up --build   # no GPU
#
# The gateway is the only public endpoint (port 50051). Bearer tokens are signed
# with the secret in docker/secrets/token-secret (create it first, see docs/deploy.md).

x-service-defaults: &service-defaults
  restart: unless-stopped
  stop_grace_period: 40s
  environment: &common-env
    SLAMCAST_LOG_LEVEL: info
    SLAMCAST_DRAIN_TIMEOUT: "30"

services:
  gateway:
    <<: *service-defaults
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: gateway
    image: slamcast/gateway:latest
    environment:
      <<: *common-env
      SLAMCAST_LISTEN: 0.0.0.0:50051
      SLAMCAST_METRICS_LISTEN: 0.0.0.0:9101
      SLAMCAST_MODEL_SERVER: model-server:50052
      SLAMCAST_RECONSTRUCTION: reconstruction:50053
      SLAMCAST_TOKEN_SECRET_FILE: /run/secrets/token-secret
      SLAMCAST_MAX_MESSAGE_BYTES: "67108864"
      SLAMCAST_MAX_REQUESTS_PER_SECOND: "200"
    secrets:
      - token-secret
    ports:
      - "50051:50051"
    # gRPC channels connect lazily, so the gateway needs no start order of its backends.

  model-server:
    <<: *service-defaults
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: model-server
    image: slamcast/model-server:latest
    environment:
      <<: *common-env
      SLAMCAST_LISTEN: 0.0.0.0:50052
      SLAMCAST_METRICS_LISTEN: 0.0.0.0:9102
      SLAMCAST_MODEL_DATA_DIR: /var/lib/slamcast/data
      SLAMCAST_SESSION_TTL: "600"
      SLAMCAST_SNAPSHOT_INTERVAL: "60"
      SLAMCAST_CODEC: compact
      # The model-server ring the gateway and the reconstruction route by, and this replica's
      # entry in it: with more replicas, scenes a replica no longer owns are handed over.
      SLAMCAST_PEERS: model-server:50052
      SLAMCAST_ADVERTISE_ADDRESS: model-server:50052
    volumes:
      - model-data:/var/lib/slamcast/data

  reconstruction:
    <<: *service-defaults
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: reconstruction
      args:
        CUDA_ARCHITECTURES: "90"
    image: slamcast/reconstruction:latest
    environment:
      <<: *common-env
      SLAMCAST_LISTEN: 0.0.0.0:50053
      SLAMCAST_METRICS_LISTEN: 0.0.0.0:9103
      SLAMCAST_MODEL_SERVER: model-server:50052
      SLAMCAST_DEVICE: cuda
      SLAMCAST_PACKAGE_BLOCKS: "512"
    depends_on:
      - model-server
    networks:
      default:
        aliases: [reconstruction]
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: all
              capabilities: [gpu]

  prometheus:
    image: prom/prometheus:v2.53.0
    restart: unless-stopped
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.retention.time=7d
    volumes:
      - ./prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - prometheus-data:/prometheus
    ports:
      - "9090:9090"

  grafana:
    image: grafana/grafana:11.1.0
    restart: unless-stopped
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/dashboards:/var/lib/grafana/dashboards:ro
    ports:
      - "3000:3000"
    depends_on:
      - prometheus

secrets:
  token-secret:
    file: ./secrets/token-secret

volumes:
  model-data:
  prometheus-data:
