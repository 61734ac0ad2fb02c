slamcast_test(gateway_tests
  SOURCES
    fixture.cpp
    gateway_process_test.cpp
    gateway_test.cpp
    gateway_tls_test.cpp
    test_backend.cpp
  DEPS slamcast::gateway rpc_test_support
  LABELS integration tsan
  TIMEOUT 300)
target_include_directories(gateway_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/rpc)
target_compile_definitions(gateway_tests PRIVATE
  SLAMCAST_GATEWAY_BIN="$<TARGET_FILE:slamcast-gateway>"
  SLAMCAST_HEALTHCHECK_BIN="$<TARGET_FILE:slamcast-healthcheck>")
add_dependencies(gateway_tests slamcast-gateway slamcast-healthcheck)
