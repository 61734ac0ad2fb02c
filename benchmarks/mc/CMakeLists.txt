if(TARGET slamcast_bench_blocks)
  slamcast_benchmark(mc_bench SOURCES mc_bench.cpp DEPS slamcast_bench_blocks CLI11::CLI11)
endif()
