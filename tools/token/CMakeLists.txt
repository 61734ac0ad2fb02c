add_executable(slamcast-token main.cpp)
target_link_libraries(slamcast-token PRIVATE slamcast::rpc)
target_compile_options(slamcast-token PRIVATE ${SLAMCAST_WARNINGS})
