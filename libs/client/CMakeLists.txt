# slamcast::client: the exploration client SDK (connection, resume, adaptive requests, decoding,
# meshing, local model, peers, textures, resets, picking) and a CPU renderer of its meshes.
slamcast_library(client
  SOURCES
    src/explore_client.cpp
    src/model_store.cpp
    src/rate_control.cpp
    src/render.cpp
  DEPS
    slamcast::core
    slamcast::mc
    slamcast::codec
    slamcast::rpc
    slamcast::dataset_core
  PRIVATE_DEPS
    slamcast::protos
    slamcast::proto_convert
    slamcast::frame_codec
    spdlog::spdlog)
