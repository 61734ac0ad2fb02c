# The exploration client's local work per core: applying batches to the model store, meshing on
# the meshing pool, and decoding + applying + meshing as the SDK's threads do it.
slamcast_benchmark(client_bench SOURCES client_bench.cpp DEPS slamcast_bench_blocks slamcast::client slamcast::model_server slamcast::protos)
target_compile_definitions(client_bench PRIVATE SLAMCAST_BINARY_DIR="${PROJECT_BINARY_DIR}")
