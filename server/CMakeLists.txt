# server/learner: all NP-REPS maths (no gRPC, no SQLite); the learner library follows.

# --- server/service: the daemon's pieces (experiment configs, the SQLite store, the experiment
# manager, the gRPC service) and the reps-server binary. Owned by the service work; the learner
# lines above are the learner's. The service links the learner only through a small interface
# (PolicyUpdater), so everything but the adapter builds and tests without it.
find_package(SQLite3 REQUIRED)
add_library(reps_service
  service/experiment_config.cc
  service/experiment_manager.cc
  service/logging.cc
  service/rollout_store.cc)
target_include_directories(reps_service PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(reps_service
  PUBLIC reps_convert reps_runtime reps_proto absl::status absl::statusor absl::strings
         absl::str_format absl::synchronization absl::time
  PRIVATE SQLite::SQLite3 Threads::Threads)
