# Block-batch codecs (no OpenCV: also built for the GPU machine and clients) and, when OpenCV
# is found, the RGB-D frame codecs as the separate target slamcast::frame_codec.
slamcast_library(codec
  SOURCES src/block_batch.cpp src/mc_compact.cpp src/zstd_frames.cpp
  DEPS slamcast::core
  PRIVATE_DEPS zstd::libzstd_shared)

if(SLAMCAST_HAVE_OPENCV)
  slamcast_library(frame_codec
    SOURCES src/frame_codec.cpp
    DEPS slamcast::core
    PRIVATE_DEPS slamcast::codec ${OpenCV_LIBS})
  target_include_directories(slamcast_frame_codec SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()

# Trains the mc-compact priors from blocks in a batch file (see tools/train_compact_priors.cpp).
add_executable(train_compact_priors tools/train_compact_priors.cpp)
target_link_libraries(train_compact_priors PRIVATE slamcast::codec slamcast::mc)
target_compile_options(train_compact_priors PRIVATE ${SLAMCAST_WARNINGS})
