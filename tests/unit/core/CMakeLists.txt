slamcast_test(core_tests
  SOURCES block_key_test.cpp device_test.cpp thread_pool_test.cpp math_test.cpp
  DEPS slamcast::core
  LABELS unit tsan)
