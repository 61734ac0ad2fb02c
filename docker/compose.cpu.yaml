# Override for machines without an NVIDIA GPU. Compose cannot delete the GPU
# reservation of the base file, so this file parks the GPU service in the `gpu`
# profile (it is not started unless asked for) and runs `reconstruction-cpu`,
# the same service on its CPU backend, under the network name `reconstruction`.
#
#   docker compose -f docker/compose.yaml -f docker/compose.cpu.yaml up --build
services:
  reconstruction:
    profiles: [gpu]

  reconstruction-cpu:
    restart: unless-stopped
    stop_grace_period: 40s
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: reconstruction-cpu
    image: slamcast/reconstruction-cpu:latest
    environment:
      SLAMCAST_LOG_LEVEL: info
      SLAMCAST_DRAIN_TIMEOUT: "30"
      SLAMCAST_LISTEN: 0.0.0.0:50053
      SLAMCAST_METRICS_LISTEN: 0.0.0.0:9103
      SLAMCAST_MODEL_SERVER: model-server:50052
      SLAMCAST_DEVICE: cpu
      SLAMCAST_VOXEL_SIZE: "0.01"
      SLAMCAST_PACKAGE_BLOCKS: "512"
    networks:
      default:
        aliases: [reconstruction]
    depends_on:
      - model-server
