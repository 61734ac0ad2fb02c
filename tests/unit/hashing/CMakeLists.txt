set(hashing_test_sources set_test.cpp map_test.cpp concurrency_test.cpp)

slamcast_test(hashing_tests
  SOURCES ${hashing_test_sources}
  DEPS slamcast::hashing
  LABELS unit tsan)

if(SLAMCAST_HAVE_CUDA)
  # The same bodies on the CUDA backend, plus kernels that use the device view.
  slamcast_test(hashing_gpu_tests
    SOURCES ${hashing_test_sources} device_view_test.cu
    DEPS slamcast::hashing slamcast::core_cuda
    LABELS gpu)
  target_compile_definitions(hashing_gpu_tests PRIVATE SLAMCAST_TEST_CUDA=1)
  target_compile_options(hashing_gpu_tests PRIVATE $<$<COMPILE_LANGUAGE:CUDA>:--extended-lambda --expt-relaxed-constexpr>)
endif()
