# slamcast::model_server: the model server's scenes, sessions, persistence and gRPC services;
# slamcast-model-server is its thin main.
find_package(ZLIB REQUIRED)
slamcast_library(model_server
  SOURCES
    src/config.cpp
    src/explore_stream.cpp
    src/frustum.cpp
    src/handoff.cpp
    src/ingest_stream.cpp
    src/journal.cpp
    src/locator.cpp
    src/mc_record.cpp
    src/metrics.cpp
    src/proto_convert.cpp
    src/relay.cpp
    src/scene.cpp
    src/scene_registry.cpp
    src/server.cpp
    src/services.cpp
    src/session.cpp
    src/storage.cpp
  DEPS
    slamcast::core
    slamcast::hashing
    slamcast::mc
    slamcast::codec
    slamcast::rpc
    slamcast::protos
    slamcast::proto_convert
  PRIVATE_DEPS
    ZLIB::ZLIB
    spdlog::spdlog)

add_executable(slamcast-model-server main.cpp)
target_link_libraries(slamcast-model-server PRIVATE slamcast::model_server)
target_compile_options(slamcast-model-server PRIVATE ${SLAMCAST_WARNINGS})

# The paper's fixed-rate benchmark client (benchmarks/server, the explore CLI's --bench).
slamcast_library(explore_bench
  SOURCES bench/src/bench_client.cpp
  DEPS slamcast::rpc slamcast::protos)
target_include_directories(slamcast_explore_bench PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/bench/include)
