# proto/reps/v1: the wire contract. protoc + grpc_cpp_plugin generate C++ into the build tree;
# the library `reps_proto` carries the messages and the service stubs. Consumers include
# "reps/v1/<file>.pb.h" / "reps/v1/<file>.grpc.pb.h".
#
# gRPC and Protobuf are found here with GLOBAL imported targets, so sibling folders (server/,
# client/, tests/) can name gRPC::grpc++ and protobuf::libprotobuf without finding them again.
find_package(Protobuf REQUIRED GLOBAL)
find_package(gRPC CONFIG REQUIRED GLOBAL)

set(REPS_PROTO_FILES experiment rollout policy learner_service)
set(REPS_PROTO_GRPC_FILES learner_service)

set(_out ${CMAKE_CURRENT_BINARY_DIR})
set(_srcs "")
set(_protos "")
foreach(name ${REPS_PROTO_FILES})
  list(APPEND _protos ${CMAKE_CURRENT_SOURCE_DIR}/reps/v1/${name}.proto)
endforeach()

foreach(name ${REPS_PROTO_FILES})
  set(_proto ${CMAKE_CURRENT_SOURCE_DIR}/reps/v1/${name}.proto)
  set(_gen ${_out}/reps/v1/${name}.pb.cc ${_out}/reps/v1/${name}.pb.h)
  set(_args --cpp_out=${_out})
  if(name IN_LIST REPS_PROTO_GRPC_FILES)
    list(APPEND _gen ${_out}/reps/v1/${name}.grpc.pb.cc ${_out}/reps/v1/${name}.grpc.pb.h)
    list(APPEND _args --grpc_out=${_out}
      --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>)
  endif()
  add_custom_command(
    OUTPUT ${_gen}
    COMMAND protobuf::protoc -I ${CMAKE_CURRENT_SOURCE_DIR} ${_args} ${_proto}
    DEPENDS ${_protos} protobuf::protoc gRPC::grpc_cpp_plugin
    COMMENT "protoc reps/v1/${name}.proto"
    VERBATIM)
  list(APPEND _srcs ${_gen})
endforeach()

add_library(reps_proto ${_srcs})
target_include_directories(reps_proto PUBLIC ${_out})
target_link_libraries(reps_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
# Generated code is not ours to make -Wextra clean.
target_compile_options(reps_proto PRIVATE -w)
