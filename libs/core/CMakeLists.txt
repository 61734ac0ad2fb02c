slamcast_library(core
  SOURCES src/error.cpp src/thread_pool.cpp src/device.cpp
  DEPS Threads::Threads)

if(SLAMCAST_HAVE_CUDA)
  target_compile_definitions(slamcast_core PRIVATE SLAMCAST_CORE_CUDA=1)
  target_link_libraries(slamcast_core PUBLIC CUDA::cudart_static)
  # Device-side helpers (checked calls, buffers) for the CUDA code of other libraries.
  add_library(slamcast_core_cuda INTERFACE)
  target_include_directories(slamcast_core_cuda INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/cuda/include)
  target_link_libraries(slamcast_core_cuda INTERFACE slamcast_core CUDA::cudart_static)
  add_library(slamcast::core_cuda ALIAS slamcast_core_cuda)
endif()
