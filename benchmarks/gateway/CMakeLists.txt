slamcast_benchmark(gateway_relay_bench SOURCES relay_bench.cpp DEPS slamcast_bench_rpc)
target_compile_definitions(gateway_relay_bench PRIVATE SLAMCAST_GATEWAY_BIN="$<TARGET_FILE:slamcast-gateway>")
add_dependencies(gateway_relay_bench slamcast-gateway)
