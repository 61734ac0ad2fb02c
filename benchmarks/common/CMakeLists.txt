# What the benchmarks share (headers under include/slamcast/bench, namespace slamcast::bench):
#   slamcast_bench_support  timing and statistics, child processes, Markdown tables, test data
#   slamcast_bench_blocks   TSDF block models: synthetic, 7-Scenes fused by libs/fusion, batch files
#   slamcast_bench_rpc      gRPC load: the batch backend and its viewers, an Ingest source
# All CUDA-free; only slamcast_bench_rpc uses gRPC.
add_library(slamcast_bench_support STATIC src/measure.cpp src/process.cpp src/table.cpp src/data.cpp)
target_include_directories(slamcast_bench_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(slamcast_bench_support PUBLIC slamcast::core)
target_compile_options(slamcast_bench_support PRIVATE ${SLAMCAST_WARNINGS})
target_compile_definitions(slamcast_bench_support PRIVATE SLAMCAST_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

if(NOT CLI11_FOUND)
  message(STATUS "slamcast: CLI11 not found, the block-model benchmarks are not built")
  return()
endif()

# 7-Scenes through libs/fusion needs the dataset readers, hence OpenCV.
add_library(slamcast_bench_blocks STATIC src/block_source.cpp)
target_link_libraries(slamcast_bench_blocks PUBLIC slamcast_bench_support slamcast::mc slamcast::codec
  PRIVATE CLI11::CLI11)
target_compile_options(slamcast_bench_blocks PRIVATE ${SLAMCAST_WARNINGS})
target_compile_definitions(slamcast_bench_blocks PRIVATE SLAMCAST_BINARY_DIR="${PROJECT_BINARY_DIR}")
if(SLAMCAST_HAVE_OPENCV)
  target_compile_definitions(slamcast_bench_blocks PRIVATE SLAMCAST_BENCH_HAVE_OPENCV=1)
  target_link_libraries(slamcast_bench_blocks PRIVATE slamcast::dataset slamcast::fusion)
endif()

if(SLAMCAST_HAVE_SERVICES)
  add_library(slamcast_bench_rpc STATIC src/batch_load.cpp src/ingest_source.cpp)
  target_link_libraries(slamcast_bench_rpc PUBLIC slamcast_bench_blocks slamcast::rpc slamcast::protos)
  target_compile_options(slamcast_bench_rpc PRIVATE ${SLAMCAST_WARNINGS})
endif()
