add_executable(slamcast-synth slamcast_synth.cpp)
target_link_libraries(slamcast-synth PRIVATE slamcast::dataset CLI11::CLI11)
target_compile_options(slamcast-synth PRIVATE ${SLAMCAST_WARNINGS})
