cmake_minimum_required(VERSION 3.25)
project(slamcast VERSION 0.1.0 LANGUAGES C CXX)

# ---------------------------------------------------------------------------
# Options
# ---------------------------------------------------------------------------
set(SLAMCAST_CUDA "AUTO" CACHE STRING "Build the CUDA backends: AUTO (when nvcc is found), ON, OFF")
set_property(CACHE SLAMCAST_CUDA PROPERTY STRINGS AUTO ON OFF)
set(SLAMCAST_SERVICES "AUTO" CACHE STRING
    "Build gRPC services, clients and the libraries that need OpenCV: AUTO (when gRPC, Protobuf and OpenCV are found), ON, OFF")
set_property(CACHE SLAMCAST_SERVICES PROPERTY STRINGS AUTO ON OFF)
option(SLAMCAST_BUILD_TESTS "Build the test suite" ON)
option(SLAMCAST_BUILD_BENCHMARKS "Build the benchmarks" ON)
option(SLAMCAST_BUILD_FUZZERS "Build libFuzzer targets (needs clang)" OFF)
set(SLAMCAST_SANITIZER "" CACHE STRING "Sanitizer for host code: '', address, thread")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# Every executable (services, tools, tests, benchmarks) lands in <build>/bin.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(SlamcastCuda)
include(SlamcastDependencies)
include(SlamcastTargets)

if(SLAMCAST_BUILD_TESTS)
  enable_testing()
endif()

# ---------------------------------------------------------------------------
# Components. Each directory is optional so that a partial tree still builds;
# what needs gRPC/OpenCV is only added when SLAMCAST_HAVE_SERVICES is set.
# ---------------------------------------------------------------------------
set(SLAMCAST_GPU_LIBS core hashing fusion mc codec dataset)
set(SLAMCAST_SERVICE_LIBS rpc client)
foreach(lib IN LISTS SLAMCAST_GPU_LIBS)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/libs/${lib}/CMakeLists.txt)
    add_subdirectory(libs/${lib})
  endif()
endforeach()
if(SLAMCAST_HAVE_SERVICES)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/protos/CMakeLists.txt)
    add_subdirectory(protos)
  endif()
  foreach(lib IN LISTS SLAMCAST_SERVICE_LIBS)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/libs/${lib}/CMakeLists.txt)
      add_subdirectory(libs/${lib})
    endif()
  endforeach()
  foreach(dir services/model-server services/reconstruction services/gateway clients/capture clients/explore tools/token tools/healthcheck)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
      add_subdirectory(${dir})
    endif()
  endforeach()
endif()

# Dataset tools (slamcast-synth) need the image writers, hence OpenCV.
if(SLAMCAST_HAVE_OPENCV AND CLI11_FOUND AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/tools/dataset/CMakeLists.txt)
  add_subdirectory(tools/dataset)
endif()

if(SLAMCAST_BUILD_TESTS AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/tests/CMakeLists.txt)
  add_subdirectory(tests)
endif()
if(SLAMCAST_BUILD_BENCHMARKS AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/benchmarks/CMakeLists.txt)
  add_subdirectory(benchmarks)
endif()

message(STATUS "slamcast: CUDA=${SLAMCAST_HAVE_CUDA} (arch ${CMAKE_CUDA_ARCHITECTURES}) services=${SLAMCAST_HAVE_SERVICES} sanitizer='${SLAMCAST_SANITIZER}'")

# The list of GPU test and benchmark binaries, read by scripts/gpu-bundle.sh.
get_property(slamcast_gpu_targets GLOBAL PROPERTY SLAMCAST_GPU_TARGETS)
set(slamcast_gpu_list "")
foreach(t IN LISTS slamcast_gpu_targets)
  string(APPEND slamcast_gpu_list "$<TARGET_FILE:${t}>\n")
endforeach()
file(GENERATE OUTPUT ${PROJECT_BINARY_DIR}/gpu-targets.txt CONTENT "${slamcast_gpu_list}")
