# End-to-end: capture clients -> reconstruction -> model server on loopback. Also packed for
# the GPU machine (it runs there with several sessions per GPU).
slamcast_benchmark(reconstruction_bench
  SOURCES reconstruction_bench.cpp
  DEPS slamcast::reconstruction slamcast::model_server slamcast::capture_player CLI11::CLI11 spdlog::spdlog
  GPU)
