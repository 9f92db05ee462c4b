# client/cli: the command-line side of the client. reps_cli_flags holds the connection flags
# shared by reps-cli and reps-sim; reps-cli is the operator's tool.
add_library(reps_cli_flags connection_flags.cc)
target_include_directories(reps_cli_flags PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(reps_cli_flags PUBLIC reps_client absl::flags absl::strings)

add_executable(reps-cli reps_cli_main.cc)
target_link_libraries(reps-cli PRIVATE reps_cli_flags reps_plot
  absl::flags absl::flags_parse absl::flags_usage absl::str_format)
# build/client/reps-cli, next to the library folders (the README's path).
set_target_properties(reps-cli PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/client)
