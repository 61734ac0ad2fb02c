slamcast_proto_library(rpc_test_protos
  ROOT ${CMAKE_CURRENT_SOURCE_DIR}/protos
  PROTOS slamcast/test/pipe.proto)

add_library(rpc_test_support STATIC test_support.cpp)
target_link_libraries(rpc_test_support PUBLIC slamcast::rpc rpc_test_protos OpenSSL::Crypto)

# The child process of the server tests (and the model of a service main).
add_executable(rpc_test_server pipe_server_main.cpp)
target_link_libraries(rpc_test_server PRIVATE slamcast::rpc rpc_test_protos)
target_compile_options(rpc_test_server PRIVATE ${SLAMCAST_WARNINGS})

slamcast_test(rpc_tests
  SOURCES
    auth_test.cpp
    cli_test.cpp
    client_identity_test.cpp
    client_tls_flags_test.cpp
    client_test.cpp
    metrics_test.cpp
    retrying_directory_test.cpp
    routing_test.cpp
    server_test.cpp
    status_test.cpp
    stream_test.cpp
    tls_reload_test.cpp
    token_tool_test.cpp
  DEPS rpc_test_support slamcast::protos
  LABELS unit tsan)
target_compile_definitions(rpc_tests PRIVATE
  RPC_TEST_SERVER="$<TARGET_FILE:rpc_test_server>"
  SLAMCAST_TOKEN_TOOL="$<TARGET_FILE:slamcast-token>")
add_dependencies(rpc_tests rpc_test_server slamcast-token)

slamcast_test(proto_convert_tests
  SOURCES proto_convert_test.cpp
  DEPS slamcast::proto_convert
  LABELS unit)
