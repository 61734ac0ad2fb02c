# Many viewers against slamcast-model-server on loopback (the paper's fixed-rate client).
slamcast_benchmark(server_bench
  SOURCES server_bench.cpp
  DEPS slamcast_bench_rpc slamcast::explore_bench slamcast::protos CLI11::CLI11)
target_compile_definitions(server_bench PRIVATE
  SLAMCAST_MODEL_SERVER_BINARY="$<TARGET_FILE:slamcast-model-server>")
add_dependencies(server_bench slamcast-model-server)
