# Block sources shared by the codec and meshing benchmarks (7-Scenes through libs/fusion needs
# the dataset readers, hence OpenCV).
add_library(slamcast_bench_blocks STATIC block_source.cpp)
target_include_directories(slamcast_bench_blocks PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(slamcast_bench_blocks PUBLIC slamcast::mc slamcast::codec)
target_compile_options(slamcast_bench_blocks PRIVATE ${SLAMCAST_WARNINGS})
target_compile_definitions(slamcast_bench_blocks PRIVATE SLAMCAST_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
if(SLAMCAST_HAVE_OPENCV)
  target_compile_definitions(slamcast_bench_blocks PRIVATE SLAMCAST_BENCH_HAVE_OPENCV=1)
  target_link_libraries(slamcast_bench_blocks PRIVATE slamcast::dataset slamcast::fusion)
endif()

find_package(draco CONFIG QUIET)
if(draco_FOUND)
  slamcast_benchmark(codec_bench SOURCES codec_bench.cpp DEPS slamcast_bench_blocks draco::draco)
  target_compile_definitions(codec_bench PRIVATE SLAMCAST_BINARY_DIR="${PROJECT_BINARY_DIR}")
else()
  message(STATUS "slamcast: draco not found, codec_bench not built")
endif()
