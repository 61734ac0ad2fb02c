# C++ and gRPC code generated from the .proto files.
#
# slamcast_proto_library(<target> ROOT <dir> PROTOS <file.proto>... [DEPS <target>...])
# generates <name>.pb.{h,cc} and <name>.grpc.pb.{h,cc} for every proto (paths relative to ROOT)
# into the build tree and compiles them into the library <target>. Includes are spelled
# like the proto imports: #include "slamcast/v1/explore.grpc.pb.h". The function is global, so
# tests can build their own protos with it.

set(SLAMCAST_PROTO_ROOT ${CMAKE_CURRENT_SOURCE_DIR} CACHE INTERNAL "Import root of slamcast's protos")

function(slamcast_proto_library target)
  cmake_parse_arguments(ARG "" "ROOT" "PROTOS;DEPS;IMPORT_DIRS" ${ARGN})
  if(TARGET protobuf::protoc)
    set(protoc $<TARGET_FILE:protobuf::protoc>)
  else()
    set(protoc ${Protobuf_PROTOC_EXECUTABLE})
  endif()
  set(grpc_plugin $<TARGET_FILE:gRPC::grpc_cpp_plugin>)
  set(out_dir ${CMAKE_CURRENT_BINARY_DIR}/${target}_generated)
  file(MAKE_DIRECTORY ${out_dir})
  set(import_flags -I${ARG_ROOT})
  foreach(dir IN LISTS ARG_IMPORT_DIRS)
    list(APPEND import_flags -I${dir})
  endforeach()
  set(sources "")
  foreach(proto IN LISTS ARG_PROTOS)
    string(REGEX REPLACE "\\.proto$" "" stem ${proto})
    set(generated
      ${out_dir}/${stem}.pb.cc ${out_dir}/${stem}.pb.h
      ${out_dir}/${stem}.grpc.pb.cc ${out_dir}/${stem}.grpc.pb.h)
    add_custom_command(
      OUTPUT ${generated}
      COMMAND ${protoc} ${import_flags}
              --cpp_out=${out_dir} --grpc_out=${out_dir}
              --plugin=protoc-gen-grpc=${grpc_plugin}
              ${ARG_ROOT}/${proto}
      DEPENDS ${ARG_ROOT}/${proto}
      COMMENT "protoc ${proto}"
      VERBATIM)
    list(APPEND sources ${generated})
  endforeach()
  add_library(${target}_code STATIC ${sources})
  target_include_directories(${target}_code SYSTEM PUBLIC ${out_dir})
  target_link_libraries(${target}_code PUBLIC protobuf::libprotobuf gRPC::grpc++ ${ARG_DEPS})
  # Whole archive: every message registers its descriptor, so server reflection can describe
  # each service and message even where a binary never touches some of them.
  add_library(${target} INTERFACE)
  target_link_libraries(${target} INTERFACE "$<LINK_LIBRARY:WHOLE_ARCHIVE,${target}_code>")
endfunction()

slamcast_proto_library(slamcast_protos
  ROOT ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOS
    slamcast/v1/types.proto
    slamcast/v1/capture.proto
    slamcast/v1/ingest.proto
    slamcast/v1/explore.proto
    slamcast/v1/admin.proto
    grpc/health/v1/health.proto)
add_library(slamcast::protos ALIAS slamcast_protos)
