# The gateway: a library (tests and benchmarks run gateways in-process) and its binary.
add_library(slamcast_gateway
  src/admin.cpp
  src/backends.cpp
  src/connection_pool.cpp
  src/gateway.cpp
  src/relay.cpp)
target_include_directories(slamcast_gateway PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
                                            PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(slamcast_gateway PUBLIC slamcast::rpc slamcast::protos)
target_compile_options(slamcast_gateway PRIVATE ${SLAMCAST_WARNINGS})
add_library(slamcast::gateway ALIAS slamcast_gateway)

add_executable(slamcast-gateway main.cpp)
target_link_libraries(slamcast-gateway PRIVATE slamcast::gateway)
target_compile_options(slamcast-gateway PRIVATE ${SLAMCAST_WARNINGS})
