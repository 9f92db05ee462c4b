# Tests of the service: configs, wire conversions, the SQLite store, the experiment manager,
# the gRPC service in one process, and the reps-server binary across processes. Servers listen
# on free loopback ports chosen by the kernel and are stopped by the tests.
reps_add_test(reps_service_unit_test
  SOURCES experiment_config_test.cc convert_test.cc rollout_store_test.cc
    experiment_manager_test.cc
  LIBS reps_service
  LABELS service unit)
target_include_directories(reps_service_unit_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(reps_service_unit_test PRIVATE REPS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
