slamcast_benchmark(mc_bench SOURCES mc_bench.cpp DEPS slamcast_bench_blocks)
target_compile_definitions(mc_bench PRIVATE SLAMCAST_BINARY_DIR="${PROJECT_BINARY_DIR}")
