slamcast_benchmark(rpc_stream_bench SOURCES stream_bench.cpp DEPS slamcast::rpc slamcast::protos)
