# server/learner: all NP-REPS maths (no gRPC, no SQLite).
add_library(reps_learner
  learner/linalg.cc
  learner/kernels.cc
  learner/embedding.cc
  learner/feature_stats.cc
  learner/nystrom.cc
  learner/dual.cc
  learner/policy_fit.cc
  learner/sparse_policy.cc
  learner/sparse_path.cc
  learner/window.cc
  learner/search.cc
  learner/paths.cc
  learner/feature_path.cc
  learner/kernel_path.cc
  learner/learner.cc)
target_link_libraries(reps_learner PUBLIC reps_runtime Threads::Threads)
# The malloc settings of the programs that run updates; its own target so that the daemon's
# command line (reps_server_main) does not link the learner.
add_library(reps_malloc_tuning learner/malloc_tuning.cc)
target_include_directories(reps_malloc_tuning PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(reps_malloc_tuning PUBLIC absl::status absl::strings)

# --- server/service: the daemon's pieces (experiment configs, the SQLite store, the experiment
# manager, the gRPC service) and the reps-server binary. Owned by the service work; the learner
# lines above are the learner's. The service links the learner only through a small interface
# (PolicyUpdater), so everything but the adapter builds and tests without it.
find_package(SQLite3 REQUIRED)
# OpenSSL checks the TLS certificate and key before the server starts (libssl-dev comes with
# libgrpc-dev, which builds on it).
find_package(OpenSSL REQUIRED)
add_library(reps_service
  service/auth.cc
  service/data_dir.cc
  service/experiment_config.cc
  service/experiment_manager.cc
  service/learner_server.cc
  service/learner_service.cc
  service/logging.cc
  service/metrics_http.cc
  service/rollout_store.cc
  service/tls_files.cc)
target_include_directories(reps_service PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(reps_service
  PUBLIC reps_convert reps_runtime reps_proto gRPC::grpc++ absl::status absl::statusor
         absl::strings absl::str_format absl::synchronization absl::time
  PRIVATE reps_host_port gRPC::grpc++_reflection
  PRIVATE SQLite::SQLite3 OpenSSL::Crypto Threads::Threads)

# The command line of the daemon (flags, signals, port file), shared by reps-server and the
# fake-learner test server in tests/service.
add_library(reps_server_main service/server_main.cc)
target_link_libraries(reps_server_main PUBLIC reps_service reps_malloc_tuning absl::flags absl::flags_parse
  absl::flags_usage absl::flags_config)

# The production updater (the Learner behind the PolicyUpdater interface) and the binary.
add_library(reps_service_learner service/learner_updater.cc)
target_link_libraries(reps_service_learner PUBLIC reps_service reps_learner)
add_executable(reps-server reps_server_main.cc)
target_link_libraries(reps-server PRIVATE reps_server_main reps_service_learner)
