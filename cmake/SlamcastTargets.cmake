# Helpers shared by every component.

set(SLAMCAST_WARNINGS -Wall -Wextra -Wpedantic -Wno-unused-parameter)

if(SLAMCAST_SANITIZER STREQUAL "address")
  add_compile_options($<$<COMPILE_LANGUAGE:C,CXX>:-fsanitize=address,undefined> $<$<COMPILE_LANGUAGE:C,CXX>:-fno-omit-frame-pointer>)
  add_link_options(-fsanitize=address,undefined)
elseif(SLAMCAST_SANITIZER STREQUAL "thread")
  add_compile_options($<$<COMPILE_LANGUAGE:C,CXX>:-fsanitize=thread>)
  add_link_options(-fsanitize=thread)
elseif(NOT SLAMCAST_SANITIZER STREQUAL "")
  message(FATAL_ERROR "unknown SLAMCAST_SANITIZER '${SLAMCAST_SANITIZER}'")
endif()

# Fuzzing builds (preset fuzz): coverage instrumentation plus ASan/UBSan for all host code, so
# the libFuzzer targets in tests/fuzz see into the libraries.
if(SLAMCAST_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "SLAMCAST_BUILD_FUZZERS needs clang (use the fuzz preset)")
  endif()
  add_compile_options($<$<COMPILE_LANGUAGE:C,CXX>:-fsanitize=fuzzer-no-link,address,undefined>
                      $<$<COMPILE_LANGUAGE:C,CXX>:-fno-sanitize-recover=undefined>
                      $<$<COMPILE_LANGUAGE:C,CXX>:-fno-omit-frame-pointer>)
  add_link_options(-fsanitize=address,undefined)
endif()

# slamcast_library(<name> SOURCES ... [CUDA_SOURCES ...] [DEPS ...] [PRIVATE_DEPS ...])
# Defines target slamcast_<name> with alias slamcast::<name>. Public headers live
# in libs/<name>/include and never need nvcc; CUDA sources are compiled only when
# SLAMCAST_HAVE_CUDA is on, and then SLAMCAST_WITH_CUDA=1 is defined publicly.
function(slamcast_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;CUDA_SOURCES;DEPS;PRIVATE_DEPS" ${ARGN})
  set(target slamcast_${name})
  set(sources ${ARG_SOURCES})
  if(SLAMCAST_HAVE_CUDA)
    list(APPEND sources ${ARG_CUDA_SOURCES})
  endif()
  if(sources)
    add_library(${target} ${sources})
    target_include_directories(${target} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
                                         PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
    target_link_libraries(${target} PUBLIC ${ARG_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
    target_compile_options(${target} PRIVATE $<$<COMPILE_LANGUAGE:CXX>:${SLAMCAST_WARNINGS}>)
    if(SLAMCAST_HAVE_CUDA AND ARG_CUDA_SOURCES)
      target_compile_definitions(${target} PUBLIC SLAMCAST_WITH_CUDA=1)
      target_compile_options(${target} PRIVATE
        $<$<COMPILE_LANGUAGE:CUDA>:--expt-relaxed-constexpr --extended-lambda -lineinfo>)
      set_target_properties(${target} PROPERTIES CUDA_SEPARABLE_COMPILATION OFF)
      target_link_libraries(${target} PRIVATE CUDA::cudart_static)
    endif()
  else()
    add_library(${target} INTERFACE)
    target_include_directories(${target} INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
    target_link_libraries(${target} INTERFACE ${ARG_DEPS})
  endif()
  add_library(slamcast::${name} ALIAS ${target})
endfunction()

# slamcast_test(<name> SOURCES ... [DEPS ...] [LABELS ...] [TIMEOUT s])
# One GoogleTest executable registered as one ctest test. Tests labelled `gpu`
# are excluded in CI (ctest -LE gpu) and packed by scripts/gpu-bundle.sh.
function(slamcast_test name)
  cmake_parse_arguments(ARG "" "TIMEOUT" "SOURCES;DEPS;LABELS;ARGS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main GTest::gmock)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests/support/include)
  target_compile_options(${name} PRIVATE $<$<COMPILE_LANGUAGE:CXX>:${SLAMCAST_WARNINGS}>)
  target_compile_definitions(${name} PRIVATE
    SLAMCAST_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    SLAMCAST_BINARY_DIR="${PROJECT_BINARY_DIR}")
  add_test(NAME ${name} COMMAND ${name} ${ARG_ARGS})
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 600)
  endif()
  set(labels ${ARG_LABELS})
  if(NOT labels)
    set(labels unit)
  endif()
  set_tests_properties(${name} PROPERTIES LABELS "${labels}" TIMEOUT ${ARG_TIMEOUT})
  if("gpu" IN_LIST labels)
    set_property(GLOBAL APPEND PROPERTY SLAMCAST_GPU_TARGETS ${name})
  endif()
endfunction()

# slamcast_benchmark(<name> SOURCES ... [DEPS ...] [GPU])
function(slamcast_benchmark name)
  cmake_parse_arguments(ARG "GPU" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS})
  target_compile_options(${name} PRIVATE $<$<COMPILE_LANGUAGE:CXX>:${SLAMCAST_WARNINGS}>)
  target_compile_definitions(${name} PRIVATE SLAMCAST_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  if(ARG_GPU)
    set_property(GLOBAL APPEND PROPERTY SLAMCAST_GPU_TARGETS ${name})
  endif()
endfunction()
