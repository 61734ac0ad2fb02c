# The glb test parses our output with nlohmann/json (Debian nlohmann-json3-dev); without it
# the rest of the suite still builds.
find_package(nlohmann_json CONFIG QUIET)
set(mc_test_sources tables_test.cpp convert_test.cpp mesh_test.cpp lod_test.cpp mesh_blocks_test.cpp test_blocks.cpp)
set(mc_test_deps slamcast::mc)
if(nlohmann_json_FOUND)
  list(APPEND mc_test_sources export_test.cpp)
  list(APPEND mc_test_deps nlohmann_json::nlohmann_json)
else()
  message(STATUS "slamcast: nlohmann_json not found, mc export tests not built")
endif()
slamcast_test(mc_tests SOURCES ${mc_test_sources} DEPS ${mc_test_deps} LABELS unit tsan)
