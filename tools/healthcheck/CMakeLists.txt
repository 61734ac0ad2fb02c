add_executable(slamcast-healthcheck main.cpp)
target_link_libraries(slamcast-healthcheck PRIVATE slamcast::rpc slamcast::protos)
target_compile_options(slamcast-healthcheck PRIVATE ${SLAMCAST_WARNINGS})
