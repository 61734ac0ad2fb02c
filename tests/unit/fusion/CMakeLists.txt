# fusion_tests: the CPU pipeline (label unit). fusion_concurrency_tests: process()
# against concurrent extraction (label tsan too: CI runs it under ThreadSanitizer).
# fusion_slow_tests: tracking on 7scenes-300 at 5 mm (label slow). fusion_gpu_tests:
# the CUDA backend against the CPU oracle (label gpu).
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
