# Many viewers against slamcast-model-server on loopback (the paper's fixed-rate client).
slamcast_benchmark(server_bench
  SOURCES server_bench.cpp
  DEPS slamcast_bench_rpc slamcast::explore_bench slamcast::protos CLI11::CLI11)
target_compile_definitions(server_bench PRIVATE
  SLAMCAST_MODEL_SERVER_BINARY="$<TARGET_FILE:slamcast-model-server>")
add_dependencies(server_bench slamcast-model-server)

# A 7-Scenes-sized scene handed between two in-process model servers (ingest.proto, step 7).
slamcast_benchmark(handoff_bench
  SOURCES handoff_bench.cpp
  DEPS slamcast::model_server slamcast_bench_rpc CLI11::CLI11 spdlog::spdlog)
