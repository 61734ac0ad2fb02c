# slamcast-explore: the exploration CLI (SDK front end, exports, pictures, the benchmark client).
add_executable(slamcast-explore main.cpp)
target_link_libraries(slamcast-explore PRIVATE slamcast::client slamcast::explore_bench slamcast::dataset spdlog::spdlog)
target_compile_options(slamcast-explore PRIVATE ${SLAMCAST_WARNINGS})
