# The whole chain as the demo runs it: binaries on loopback, capture through the gateway, viewers.
if(TARGET slamcast-reconstruction AND TARGET slamcast-capture)
  slamcast_test(e2e_tests
    SOURCES chain_test.cpp
    DEPS slamcast::client slamcast::dataset rpc_test_support slamcast::protos
    LABELS e2e
    TIMEOUT 300)
  target_include_directories(e2e_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/rpc)
  target_compile_definitions(e2e_tests PRIVATE
    SLAMCAST_MODEL_SERVER_BIN="$<TARGET_FILE:slamcast-model-server>"
    SLAMCAST_RECONSTRUCTION_BIN="$<TARGET_FILE:slamcast-reconstruction>"
    SLAMCAST_GATEWAY_BIN="$<TARGET_FILE:slamcast-gateway>"
    SLAMCAST_CAPTURE_BIN="$<TARGET_FILE:slamcast-capture>"
    SLAMCAST_EXPLORE_BIN="$<TARGET_FILE:slamcast-explore>")
  add_dependencies(e2e_tests slamcast-model-server slamcast-reconstruction slamcast-gateway slamcast-capture
                   slamcast-explore)
endif()
