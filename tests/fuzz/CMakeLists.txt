# libFuzzer targets, one per decoder (preset fuzz: clang, SLAMCAST_BUILD_FUZZERS=ON). Each also
# gets a ctest labelled `fuzz` that fuzzes for SLAMCAST_FUZZ_SECONDS from the committed corpus
# (new inputs go to the build tree); scripts/test.sh runs them in CI. The normal build replays
# the corpus through the same targets (tests/unit/codec: fuzz_replay_*).
#   build/fuzz/tests/fuzz/fuzz_mc_compact -max_total_time=600 tests/fuzz/corpus/mc_compact   # longer, by hand
set(SLAMCAST_FUZZ_SECONDS 20 CACHE STRING "Seconds each fuzz target runs in its ctest")

set(fuzz_targets block_batch mc_compact)
if(TARGET slamcast::frame_codec)
  list(APPEND fuzz_targets frame_codec)
endif()
foreach(name IN LISTS fuzz_targets)
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_link_libraries(fuzz_${name} PRIVATE slamcast::codec)
  if(name STREQUAL "frame_codec")
    target_link_libraries(fuzz_${name} PRIVATE slamcast::frame_codec)
  endif()
  target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  set(work ${CMAKE_CURRENT_BINARY_DIR}/corpus-${name})
  add_test(NAME fuzz_${name}
           COMMAND sh -c "mkdir -p '${work}' && exec '$<TARGET_FILE:fuzz_${name}>' -max_total_time=${SLAMCAST_FUZZ_SECONDS} -rss_limit_mb=2048 -timeout=20 -print_final_stats=1 -artifact_prefix='${work}/' '${work}' '${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name}'")
  set_tests_properties(fuzz_${name} PROPERTIES LABELS fuzz TIMEOUT 600)
endforeach()
