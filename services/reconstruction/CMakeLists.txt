# slamcast::reconstruction: capture sessions (fusion pipeline, frame decoding, package stream to
# the model server with resends), GPU placement and the Capture service; slamcast-reconstruction
# is its thin main.
slamcast_library(reconstruction
  SOURCES
    src/block_region.cpp
    src/capture_stream.cpp
    src/config.cpp
    src/frame_decoder.cpp
    src/gpu_inventory.cpp
    src/metrics.cpp
    src/placement.cpp
    src/server.cpp
    src/session.cpp
    src/uplink.cpp
  DEPS
    slamcast::core
    slamcast::fusion
    slamcast::codec
    slamcast::frame_codec
    slamcast::rpc
    slamcast::protos
    slamcast::proto_convert
  PRIVATE_DEPS
    spdlog::spdlog)
if(SLAMCAST_HAVE_CUDA)
  # Only the runtime API (device memory for placement); the kernels live in libs/fusion.
  target_link_libraries(slamcast_reconstruction PRIVATE CUDA::cudart_static)
  target_compile_definitions(slamcast_reconstruction PRIVATE SLAMCAST_RECONSTRUCTION_CUDA=1)
endif()

add_executable(slamcast-reconstruction main.cpp)
target_link_libraries(slamcast-reconstruction PRIVATE slamcast::reconstruction)
target_compile_options(slamcast-reconstruction PRIVATE ${SLAMCAST_WARNINGS})
