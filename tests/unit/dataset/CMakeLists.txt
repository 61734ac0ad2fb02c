# dataset_tests: the OpenCV-free core always; the image readers and writers when
# OpenCV is there (slamcast::dataset).
set(dataset_test_sources
  frame_test.cpp association_test.cpp trajectory_test.cpp layout_test.cpp synthetic_test.cpp)
set(dataset_test_deps slamcast::dataset_core)
if(SLAMCAST_HAVE_OPENCV)
  list(APPEND dataset_test_sources reader_test.cpp)
  list(APPEND dataset_test_deps slamcast::dataset ${OpenCV_LIBS})
endif()
slamcast_test(dataset_tests
  SOURCES ${dataset_test_sources}
  DEPS ${dataset_test_deps}
  LABELS unit)
if(SLAMCAST_HAVE_OPENCV)
  target_include_directories(dataset_tests SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()
