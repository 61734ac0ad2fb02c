slamcast_test(codec_tests
  SOURCES block_batch_test.cpp mc_compact_test.cpp codec_test_blocks.cpp
  DEPS slamcast::codec slamcast::mc
  LABELS unit tsan)

if(TARGET slamcast::frame_codec)
  slamcast_test(frame_codec_tests
    SOURCES frame_codec_test.cpp
    DEPS slamcast::frame_codec
    LABELS unit)
endif()

# The fuzz targets' corpus and regression inputs (tests/fuzz/corpus), replayed through the same
# target code without libFuzzer on every test run.
set(fuzz_dir ${PROJECT_SOURCE_DIR}/tests/fuzz)
set(replay_targets block_batch mc_compact)
if(TARGET slamcast::frame_codec)
  list(APPEND replay_targets frame_codec)
endif()
foreach(name IN LISTS replay_targets)
  add_executable(fuzz_replay_${name} ${fuzz_dir}/fuzz_${name}.cpp ${fuzz_dir}/replay_main.cpp)
  target_link_libraries(fuzz_replay_${name} PRIVATE slamcast::codec)
  if(name STREQUAL "frame_codec")
    target_link_libraries(fuzz_replay_${name} PRIVATE slamcast::frame_codec)
  endif()
  add_test(NAME fuzz_replay_${name} COMMAND fuzz_replay_${name} ${fuzz_dir}/corpus/${name})
  set_tests_properties(fuzz_replay_${name} PROPERTIES LABELS unit TIMEOUT 120)
endforeach()

# Writes the fuzzers' seed corpus (run by hand after format changes: see tests/fuzz/make_corpus.cpp).
if(TARGET slamcast::frame_codec)
  add_executable(fuzz_make_corpus ${fuzz_dir}/make_corpus.cpp codec_test_blocks.cpp)
  target_include_directories(fuzz_make_corpus PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(fuzz_make_corpus PRIVATE slamcast::codec slamcast::frame_codec slamcast::mc)
  target_compile_definitions(fuzz_make_corpus PRIVATE SLAMCAST_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
