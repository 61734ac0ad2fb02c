# The exploration SDK and CLI against real servers on loopback.
slamcast_test(client_integration_tests
  SOURCES client_test.cpp explore_cli_test.cpp tcp_proxy.cpp
  DEPS slamcast::client slamcast::gateway slamcast::dataset model_server_test_support rpc_test_support slamcast::protos
  LABELS integration
  TIMEOUT 300)
target_include_directories(client_integration_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/services/model_server
  ${PROJECT_SOURCE_DIR}/tests/unit/rpc)
target_compile_definitions(client_integration_tests PRIVATE
  SLAMCAST_EXPLORE_BIN="$<TARGET_FILE:slamcast-explore>")
add_dependencies(client_integration_tests slamcast-explore)
