slamcast_proto_library(rpc_test_protos
  ROOT ${CMAKE_CURRENT_SOURCE_DIR}/protos
  PROTOS slamcast/test/pipe.proto)

add_library(rpc_test_support STATIC test_support.cpp)
target_link_libraries(rpc_test_support PUBLIC slamcast::rpc rpc_test_protos OpenSSL::Crypto)

# The child process of the server tests (and the model of a service main).
add_executable(rpc_test_server pipe_server_main.cpp)
target_link_libraries(rpc_test_server PRIVATE slamcast::rpc rpc_test_protos)
target_compile_options(rpc_test_server PRIVATE ${SLAMCAST_WARNINGS})

# Under ThreadSanitizer (preset tsan) the child-process tools' tests and TLS rotation are left out
# (run in the normal stage): the tools start no threads of ours, and rotation hands files to
# gRPC's certificate provider, whose handshakes under TSAN time out on 2 busy cores (and once
# crashed in gRPC's uninstrumented teardown of a TLS transport).
set(rpc_tsan_args)
if(SLAMCAST_SANITIZER STREQUAL "thread")
  set(rpc_tsan_args --gtest_filter=-Healthcheck.*:TokenTool.*:TlsReload*)
endif()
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
  ARGS ${rpc_tsan_args}
  LABELS unit tsan)
target_compile_definitions(rpc_tests PRIVATE
  RPC_TEST_SERVER="$<TARGET_FILE:rpc_test_server>"
  SLAMCAST_TOKEN_TOOL="$<TARGET_FILE:slamcast-token>")
add_dependencies(rpc_tests rpc_test_server)
if(NOT SLAMCAST_SANITIZER STREQUAL "thread")
  add_dependencies(rpc_tests slamcast-token)  # the TokenTool tests, left out under TSAN
endif()

slamcast_test(proto_convert_tests
  SOURCES proto_convert_test.cpp
  DEPS slamcast::proto_convert
  LABELS unit)
