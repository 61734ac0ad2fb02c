# slamcast::fusion — voxel-block-hashing reconstruction (tracking, allocation,
# integration, raycasting, swap-out, stream set), CPU backend always, CUDA
# backend when nvcc is found. Per-element code in src/common is shared; no FMA
# contraction on either side, so the CPU results are an exact oracle for CUDA.
slamcast_library(fusion
  SOURCES src/pipeline.cpp src/options.cpp src/stream_ema.cpp src/surface.cpp src/host_storage.cpp src/cpu/cpu_backend.cpp
  CUDA_SOURCES src/cuda/cuda_backend.cu
  DEPS slamcast::core slamcast::hashing slamcast::dataset_core
  PRIVATE_DEPS Eigen3::Eigen)
if(SLAMCAST_HAVE_CUDA)
  target_link_libraries(slamcast_fusion PRIVATE slamcast::core_cuda)
  # The resource report of every kernel (registers, spills) in the build log.
  target_compile_options(slamcast_fusion PRIVATE $<$<COMPILE_LANGUAGE:CUDA>:-Xptxas=-v>)
endif()
target_compile_options(slamcast_fusion PRIVATE
  "$<$<COMPILE_LANGUAGE:CXX>:-ffp-contract=off;-fopenmp-simd>"
  $<$<COMPILE_LANGUAGE:CUDA>:-fmad=false>)
