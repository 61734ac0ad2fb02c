# fusion_bench: ms per frame per stage (CPU; 7-Scenes through the OpenCV readers).
# fusion_gpu_bench: the same with the CUDA backend (synthetic frames, or packed
# frames: no OpenCV on the GPU machine), also several sessions on one GPU.
# fusion_frame_pack: writes a packed frame file of a dataset folder (the GPU
# bench's input; needs the OpenCV readers).
# fusion_open3d_bench: Open3D 0.16's
# ScalableTSDFVolume on the same frames, poses and voxel sizes, and the Chamfer
# distance between the two surfaces.
if(NOT CLI11_FOUND)
  message(STATUS "slamcast: CLI11 not found, the fusion benchmarks are not built")
  return()
endif()
set(fusion_bench_deps slamcast::fusion slamcast::dataset_core zstd::libzstd_shared CLI11::CLI11)
slamcast_benchmark(fusion_bench SOURCES fusion_bench.cpp DEPS ${fusion_bench_deps})
if(SLAMCAST_HAVE_OPENCV)
  target_link_libraries(fusion_bench PRIVATE slamcast::dataset)
  target_compile_definitions(fusion_bench PRIVATE SLAMCAST_BENCH_READERS=1)
  slamcast_benchmark(fusion_frame_pack SOURCES fusion_frame_pack.cpp DEPS ${fusion_bench_deps} slamcast::dataset)
  target_compile_definitions(fusion_frame_pack PRIVATE SLAMCAST_BENCH_READERS=1)
endif()

# fusion_tracking_bench: tracking accuracy against the provided poses and CPU ms
# of raycast + ICP on 7scenes-300.
if(SLAMCAST_HAVE_OPENCV)
  slamcast_benchmark(fusion_tracking_bench SOURCES fusion_tracking_bench.cpp DEPS ${fusion_bench_deps} slamcast::dataset)
  target_compile_definitions(fusion_tracking_bench PRIVATE SLAMCAST_BENCH_READERS=1)
endif()

if(SLAMCAST_HAVE_CUDA)
  slamcast_benchmark(fusion_gpu_bench SOURCES fusion_bench.cpp DEPS ${fusion_bench_deps} GPU)
  target_compile_definitions(fusion_gpu_bench PRIVATE FUSION_BENCH_CUDA=1)
endif()

find_package(Open3D CONFIG QUIET)
if(SLAMCAST_HAVE_OPENCV AND Open3D_FOUND)
  slamcast_benchmark(fusion_open3d_bench SOURCES fusion_open3d_bench.cpp
    DEPS slamcast::fusion slamcast::dataset zstd::libzstd_shared Open3D::Open3D CLI11::CLI11)
  target_compile_definitions(fusion_open3d_bench PRIVATE SLAMCAST_BENCH_READERS=1)
endif()
