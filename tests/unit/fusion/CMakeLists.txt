# fusion_tests: the CPU pipeline (label unit). fusion_concurrency_tests: process()
# against concurrent extraction and reads, and host swap storage's reserve thread
# (labels unit, tsan). fusion_slow_tests: the long tracking runs, the whole noisy
# synthetic loop and 7scenes-300 at 10 mm (label slow).
set(fusion_test_deps slamcast::fusion slamcast::dataset_core)
set(fusion_test_defs "")
if(SLAMCAST_HAVE_OPENCV)
  list(APPEND fusion_test_deps slamcast::dataset)
  set(fusion_test_defs SLAMCAST_TEST_READERS=1)
endif()

slamcast_test(fusion_tests
  SOURCES allocation_test.cpp pipeline_test.cpp surface_test.cpp stream_test.cpp ema_test.cpp tracking_test.cpp
  DEPS ${fusion_test_deps}
  LABELS unit)
target_include_directories(fusion_tests PRIVATE ${PROJECT_SOURCE_DIR}/libs/fusion/src)
target_compile_definitions(fusion_tests PRIVATE ${fusion_test_defs})
# frame_pack_test.cpp: the GPU bench's packed frame file (benchmarks/fusion/frame_pack.h).
target_sources(fusion_tests PRIVATE frame_pack_test.cpp)
target_include_directories(fusion_tests PRIVATE ${PROJECT_SOURCE_DIR}/benchmarks/fusion)
target_link_libraries(fusion_tests PRIVATE zstd::libzstd_shared)

slamcast_test(fusion_concurrency_tests
  SOURCES concurrency_test.cpp host_storage_test.cpp
  DEPS slamcast::fusion slamcast::dataset_core
  LABELS unit tsan)
# host_storage_test.cpp: the swap storage and its reserve thread (src/host_storage.h).
target_include_directories(fusion_concurrency_tests PRIVATE ${PROJECT_SOURCE_DIR}/libs/fusion/src)

slamcast_test(fusion_slow_tests
  SOURCES slow_tracking_test.cpp
  DEPS ${fusion_test_deps}
  LABELS slow
  TIMEOUT 3600)
target_compile_definitions(fusion_slow_tests PRIVATE ${fusion_test_defs})

# fusion_gpu_tests: the CUDA backend against the CPU oracle (label gpu; packed by
# scripts/gpu-bundle.sh, run on the GPU machine).
if(SLAMCAST_HAVE_CUDA)
  slamcast_test(fusion_gpu_tests
    SOURCES gpu_test.cpp
    DEPS slamcast::fusion slamcast::dataset_core
    LABELS gpu)
endif()
