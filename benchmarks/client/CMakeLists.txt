# The exploration client's local work per core: applying batches to the model store, meshing on
# the meshing pool, and decoding + applying + meshing as the SDK's threads do it.
slamcast_benchmark(client_bench SOURCES client_bench.cpp
  DEPS slamcast_bench_rpc slamcast::client slamcast::model_server CLI11::CLI11)
