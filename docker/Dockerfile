# syntax=docker/dockerfile:1
# Multi-stage images of the three slamcast services.
#
#   docker build -f docker/Dockerfile --target gateway .
#   docker build -f docker/Dockerfile --target model-server .
#   docker build -f docker/Dockerfile --target reconstruction --build-arg CUDA_ARCHITECTURES=90 .
#
#   docker build -f docker/Dockerfile --target reconstruction-cpu .   # no GPU
#
# gateway and model-server are built on Debian 12 and run on debian:12-slim; the
# reconstruction service is built in the CUDA devel image and runs on the CUDA
# runtime image. Runtime stages carry only the shared libraries the binaries need
# (scripts/collect-runtime-libs.sh) and run as an unprivileged user.

ARG CUDA_VERSION=13.0.0
ARG CUDA_ARCHITECTURES=90

# ---------------------------------------------------------------------------
FROM debian:12 AS build-cpu
WORKDIR /src
COPY scripts/install-deps.sh scripts/install-deps.sh
RUN scripts/install-deps.sh --build-only && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release -DSLAMCAST_CUDA=OFF \
      -DSLAMCAST_BUILD_TESTS=OFF -DSLAMCAST_BUILD_BENCHMARKS=OFF \
 && cmake --build /build --target slamcast-gateway slamcast-model-server slamcast-reconstruction \
      slamcast-token slamcast-healthcheck \
 && mkdir -p /opt/slamcast/bin \
 && cp /build/bin/slamcast-gateway /build/bin/slamcast-model-server /build/bin/slamcast-reconstruction \
       /build/bin/slamcast-token /build/bin/slamcast-healthcheck /opt/slamcast/bin/ \
 && scripts/collect-runtime-libs.sh /opt/slamcast/lib /opt/slamcast/bin/*

# ---------------------------------------------------------------------------
FROM nvidia/cuda:${CUDA_VERSION}-devel-ubuntu24.04 AS build-cuda
ARG CUDA_ARCHITECTURES
WORKDIR /src
COPY scripts/install-deps.sh scripts/install-deps.sh
RUN scripts/install-deps.sh --build-only && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release -DSLAMCAST_CUDA=ON \
      -DCMAKE_CUDA_ARCHITECTURES=${CUDA_ARCHITECTURES} \
      -DSLAMCAST_BUILD_TESTS=OFF -DSLAMCAST_BUILD_BENCHMARKS=OFF \
 && cmake --build /build --target slamcast-reconstruction slamcast-healthcheck \
 && mkdir -p /opt/slamcast/bin \
 && cp /build/bin/slamcast-reconstruction /build/bin/slamcast-healthcheck /opt/slamcast/bin/ \
 && scripts/collect-runtime-libs.sh /opt/slamcast/lib /opt/slamcast/bin/*

# ---------------------------------------------------------------------------
FROM debian:12-slim AS runtime-cpu
RUN useradd --system --uid 10001 --home-dir /var/lib/slamcast --create-home slamcast
COPY --from=build-cpu /opt/slamcast/lib/ /usr/local/lib/slamcast/
RUN echo /usr/local/lib/slamcast > /etc/ld.so.conf.d/slamcast.conf && ldconfig
COPY --from=build-cpu /opt/slamcast/bin/ /usr/local/bin/

FROM runtime-cpu AS gateway
USER 10001
ENV SLAMCAST_LISTEN=0.0.0.0:50051 SLAMCAST_METRICS_LISTEN=0.0.0.0:9101
EXPOSE 50051 9101
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
  CMD ["slamcast-healthcheck", "--address", "127.0.0.1:50051"]
ENTRYPOINT ["slamcast-gateway"]

FROM runtime-cpu AS model-server
USER 10001
ENV SLAMCAST_LISTEN=0.0.0.0:50052 SLAMCAST_METRICS_LISTEN=0.0.0.0:9102 SLAMCAST_MODEL_DATA_DIR=/var/lib/slamcast/data
VOLUME /var/lib/slamcast/data
EXPOSE 50052 9102
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s --retries=3 \
  CMD ["slamcast-healthcheck", "--address", "127.0.0.1:50052"]
ENTRYPOINT ["slamcast-model-server"]

# The reconstruction service on its CPU backend, for machines without a GPU
# (docker/compose.cpu.yaml).
FROM runtime-cpu AS reconstruction-cpu
USER 10001
ENV SLAMCAST_LISTEN=0.0.0.0:50053 SLAMCAST_METRICS_LISTEN=0.0.0.0:9103 SLAMCAST_DEVICE=cpu
EXPOSE 50053 9103
HEALTHCHECK --interval=10s --timeout=3s --start-period=10s --retries=3 \
  CMD ["slamcast-healthcheck", "--address", "127.0.0.1:50053"]
ENTRYPOINT ["slamcast-reconstruction"]

# ---------------------------------------------------------------------------
FROM nvidia/cuda:${CUDA_VERSION}-runtime-ubuntu24.04 AS reconstruction
RUN useradd --system --uid 10001 --home-dir /var/lib/slamcast --create-home slamcast
COPY --from=build-cuda /opt/slamcast/lib/ /usr/local/lib/slamcast/
RUN echo /usr/local/lib/slamcast > /etc/ld.so.conf.d/slamcast.conf && ldconfig
COPY --from=build-cuda /opt/slamcast/bin/ /usr/local/bin/
USER 10001
ENV SLAMCAST_LISTEN=0.0.0.0:50053 SLAMCAST_METRICS_LISTEN=0.0.0.0:9103 SLAMCAST_DEVICE=auto
EXPOSE 50053 9103
HEALTHCHECK --interval=10s --timeout=3s --start-period=10s --retries=3 \
  CMD ["slamcast-healthcheck", "--address", "127.0.0.1:50053"]
ENTRYPOINT ["slamcast-reconstruction"]
