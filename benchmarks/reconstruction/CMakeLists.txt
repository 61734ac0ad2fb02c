# End-to-end: capture clients -> reconstruction -> model server on loopback. Also packed for
# the GPU machine (it runs there with several sessions per GPU).
slamcast_benchmark(reconstruction_bench
  SOURCES reconstruction_bench.cpp
  DEPS slamcast::reconstruction slamcast::model_server slamcast::capture_player CLI11::CLI11 spdlog::spdlog
  GPU)
# decode_frame alone: the CPU cost of each arriving frame before fusion.
slamcast_benchmark(frame_decode_bench
  SOURCES frame_decode_bench.cpp
  DEPS slamcast::reconstruction slamcast::capture_player slamcast_bench_support benchmark::benchmark ${OpenCV_LIBS})
