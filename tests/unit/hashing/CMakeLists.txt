set(hashing_test_sources set_test.cpp map_test.cpp concurrency_test.cpp)

slamcast_test(hashing_tests
  SOURCES ${hashing_test_sources}
  DEPS slamcast::hashing
  LABELS unit tsan)
