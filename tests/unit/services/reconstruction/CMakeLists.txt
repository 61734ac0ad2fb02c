# reconstruction_unit_tests: placement policy, frame decoding and reset regions (pure, label unit).
# reconstruction_tests: the service on loopback with a real model server in-process (passes under
# ThreadSanitizer but is left out of the TSAN stage to keep it shorter, see DEVELOPERS.md);
# reconstruction_process_tests: the model server as a child process that is killed and
# restarted, the capture CLI and the service binary (label integration).
# reconstruction_gpu_tests: the same on CUDA sessions (label gpu, run on the device).
slamcast_test(reconstruction_unit_tests
  SOURCES placement_test.cpp frame_decoder_test.cpp block_region_test.cpp
  DEPS slamcast::reconstruction slamcast::frame_codec
  LABELS unit)

add_library(reconstruction_test_support STATIC fixture.cpp)
target_link_libraries(reconstruction_test_support PUBLIC
  slamcast::reconstruction slamcast::capture_player model_server_test_support rpc_test_support GTest::gtest)
target_include_directories(reconstruction_test_support PUBLIC
  ${PROJECT_SOURCE_DIR}/tests/unit/rpc ${PROJECT_SOURCE_DIR}/tests/unit/services/model_server)
target_compile_definitions(reconstruction_test_support PUBLIC
  SLAMCAST_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  SLAMCAST_MODEL_SERVER_BINARY="$<TARGET_FILE:slamcast-model-server>"
  SLAMCAST_CAPTURE_BINARY="$<TARGET_FILE:slamcast-capture>"
  SLAMCAST_RECONSTRUCTION_BINARY="$<TARGET_FILE:slamcast-reconstruction>")
target_compile_options(reconstruction_test_support PRIVATE ${SLAMCAST_WARNINGS})

slamcast_test(reconstruction_tests
  SOURCES service_test.cpp
  DEPS reconstruction_test_support
  LABELS integration
  TIMEOUT 300)

# reconstruction_migration_tests: two model servers behind a backends file that changes during
# a capture; the scene moves between them (label integration).
slamcast_test(reconstruction_migration_tests
  SOURCES migration_test.cpp
  DEPS reconstruction_test_support
  LABELS integration
  TIMEOUT 300)

# reconstruction_handoff_tests: model servers that follow the same backends file hand the scenes
# of ended captures (and the copies live migrations left behind) to their owners (label integration).
slamcast_test(reconstruction_handoff_tests
  SOURCES handoff_test.cpp
  DEPS reconstruction_test_support
  LABELS integration
  TIMEOUT 300)

slamcast_test(reconstruction_process_tests
  SOURCES restart_test.cpp cli_test.cpp
  DEPS reconstruction_test_support
  LABELS integration
  TIMEOUT 300)
add_dependencies(reconstruction_process_tests slamcast-model-server slamcast-capture slamcast-reconstruction)

slamcast_test(reconstruction_gpu_tests
  SOURCES gpu_test.cpp
  DEPS reconstruction_test_support
  LABELS gpu
  TIMEOUT 300)
