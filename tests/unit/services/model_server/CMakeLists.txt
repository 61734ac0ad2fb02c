add_library(model_server_test_support STATIC support.cpp)
target_link_libraries(model_server_test_support PUBLIC slamcast::model_server rpc_test_support)
target_include_directories(model_server_test_support PUBLIC ${PROJECT_SOURCE_DIR}/tests/unit/rpc)
target_compile_options(model_server_test_support PRIVATE ${SLAMCAST_WARNINGS})

# Real servers on loopback (in-process and the binary as a child process); also under
# ThreadSanitizer (label tsan): ingest, explore, sync and persistence are the concurrent paths
# (there without the bad-input and bench-client tests, single calls of one thread each).
set(model_server_tsan_args)
if(SLAMCAST_SANITIZER STREQUAL "thread")
  set(model_server_tsan_args --gtest_filter=-BadInputTest.*:BenchClientTest.*)
endif()
slamcast_test(model_server_tests
  SOURCES
    bad_input_test.cpp
    bench_client_test.cpp
    concurrency_test.cpp
    migration_test.cpp
    parts_test.cpp
    persistence_test.cpp
    service_test.cpp
    sync_test.cpp
  DEPS model_server_test_support rpc_test_support slamcast::explore_bench slamcast::protos
  ARGS ${model_server_tsan_args}
  LABELS integration tsan
  TIMEOUT 300)
target_include_directories(model_server_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/rpc)
target_compile_definitions(model_server_tests PRIVATE
  SLAMCAST_MODEL_SERVER_BINARY="$<TARGET_FILE:slamcast-model-server>")
add_dependencies(model_server_tests slamcast-model-server)

# Handoffs of stored copies between model servers of a ring (in-process, real ports, data
# directories, mutual TLS for the allow-list case); viewers of moving scenes through the gateway.
# Under ThreadSanitizer (label tsan): a complete handoff, one that waits for a capture, one broken
# off and completed after a restart, and viewers asking the ring for a scene that moves.
set(handoff_tsan_args)
if(SLAMCAST_SANITIZER STREQUAL "thread")
  set(handoff_tsan_args
    --gtest_filter=HandoffTest.TheNewestOfTwoOldHoldersWins:HandoffTest.ACaptureWaitsForTheArrival:HandoffTest.AnInterruptedHandoffCompletesNextTime:LocateTest.AViewerAtTheNewOwnerWaitsForTheHandoffToBegin:LocateTest.BadPeerQueriesAndAPeerThatHangs)
endif()
slamcast_test(model_server_handoff_tests
  SOURCES handoff_test.cpp locate_test.cpp
  DEPS model_server_test_support rpc_test_support slamcast::protos slamcast::gateway slamcast::client
  ARGS ${handoff_tsan_args}
  LABELS integration tsan
  TIMEOUT 300)
target_include_directories(model_server_handoff_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/rpc)
