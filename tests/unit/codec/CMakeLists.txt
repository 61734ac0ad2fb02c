slamcast_test(codec_tests
  SOURCES block_batch_test.cpp mc_compact_test.cpp codec_test_blocks.cpp
  DEPS slamcast::codec slamcast::mc
  LABELS unit)

if(TARGET slamcast::frame_codec)
  slamcast_test(frame_codec_tests
    SOURCES frame_codec_test.cpp
    DEPS slamcast::frame_codec
    LABELS unit)
endif()
