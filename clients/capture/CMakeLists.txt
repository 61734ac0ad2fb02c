# slamcast::capture_player: frame feeds (dataset folders, synthetic scene) and the Capture client;
# slamcast-capture is its CLI.
slamcast_library(capture_player
  SOURCES src/player.cpp
  DEPS slamcast::rpc slamcast::protos slamcast::proto_convert slamcast::dataset slamcast::frame_codec
  PRIVATE_DEPS spdlog::spdlog)

add_executable(slamcast-capture main.cpp)
target_link_libraries(slamcast-capture PRIVATE slamcast::capture_player fmt::fmt)
target_compile_options(slamcast-capture PRIVATE ${SLAMCAST_WARNINGS})
