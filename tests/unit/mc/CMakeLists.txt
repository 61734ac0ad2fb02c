find_package(nlohmann_json CONFIG REQUIRED)
slamcast_test(mc_tests
  SOURCES tables_test.cpp convert_test.cpp mesh_test.cpp lod_test.cpp mesh_blocks_test.cpp export_test.cpp
          test_blocks.cpp
  DEPS slamcast::mc nlohmann_json::nlohmann_json
  LABELS unit)
