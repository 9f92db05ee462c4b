# client/rpc: the worker's side of the wire contract. `reps_convert` converts between reps.v1
# messages and the policy runtime's types (no channels, no server code), so workers, the CLI
# and the server share one definition of the layout (and of an experiment's name).
add_library(reps_convert convert.cc experiment_name.cc)
target_include_directories(reps_convert PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(reps_convert PUBLIC reps_runtime reps_proto absl::status absl::statusor
  absl::strings)

# host:port parsing, shared by the server's --listen and the clients' --server (no gRPC).
add_library(reps_host_port host_port.cc)
target_include_directories(reps_host_port PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(reps_host_port PUBLIC absl::status absl::strings absl::time)

# The learner client: channel options, deadlines and retries (LearnerClient), the policy cache
# and the background roll-out uploader. What workers (reps-sim, the robot bridge) and reps-cli
# link.
add_library(reps_client
  learner_client.cc
  policy_cache.cc
  reachability_notes.cc
  rollout_uploader.cc)
target_include_directories(reps_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(reps_client PUBLIC reps_convert reps_host_port reps_runtime reps_proto
  gRPC::grpc++ absl::status absl::statusor absl::strings absl::synchronization absl::time Threads::Threads)
