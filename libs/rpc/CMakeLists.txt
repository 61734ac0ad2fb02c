slamcast_library(rpc
  SOURCES
    src/address.cpp
    src/auth.cpp
    src/cli.cpp
    src/client.cpp
    src/client_identity.cpp
    src/metrics.cpp
    src/routing.cpp
    src/scene_id.cpp
    src/server.cpp
    src/status.cpp
    src/tls.cpp
  DEPS
    slamcast::core
    gRPC::grpc++
    protobuf::libprotobuf
    prometheus-cpp::core
    prometheus-cpp::pull
    CLI11::CLI11
    spdlog::spdlog
  PRIVATE_DEPS
    gRPC::grpc++_reflection
    OpenSSL::Crypto)

# Under ThreadSanitizer, every executable linking slamcast::rpc gets the Abseil mutex shim that makes
# gRPC's own locking visible to TSAN (src/tsan_absl_sync.cpp).
if(SLAMCAST_SANITIZER STREQUAL "thread")
  target_sources(slamcast_rpc PRIVATE src/tsan_absl_sync.cpp)
  target_link_libraries(slamcast_rpc PRIVATE absl::synchronization ${CMAKE_DL_LIBS})
  target_link_options(slamcast_rpc INTERFACE "LINKER:--undefined=slamcast_tsan_absl_sync")
endif()

# Checked slamcast.v1 <-> core type conversions (poses, intrinsics, regions) of every service
# and client; apart from slamcast::rpc so that users of the conversions need no gRPC server code.
slamcast_library(proto_convert
  SOURCES src/proto_convert.cpp
  DEPS slamcast::core slamcast::protos)
