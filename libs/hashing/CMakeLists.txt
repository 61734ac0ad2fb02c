slamcast_library(hashing
  SOURCES src/tables.cpp src/cpu/cpu_table.cpp
  CUDA_SOURCES src/cuda/cuda_table.cu
  DEPS slamcast::core)
if(SLAMCAST_HAVE_CUDA)
  target_link_libraries(slamcast_hashing PRIVATE slamcast::core_cuda)
  # The resource report of every kernel (registers, spills) in the build log.
  target_compile_options(slamcast_hashing PRIVATE $<$<COMPILE_LANGUAGE:CUDA>:-Xptxas=-v>)
endif()
