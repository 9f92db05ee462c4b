# Tests of the service: configs, wire conversions, the SQLite store, the experiment manager,
# the gRPC service in one process, and the reps-server binary across processes. Servers listen
# on free loopback ports chosen by the kernel and are stopped by the tests.
find_package(SQLite3 REQUIRED)  # the store tests lock and fill a database from outside
reps_add_test(reps_service_unit_test
  SOURCES experiment_config_test.cc convert_test.cc rollout_store_test.cc
    experiment_manager_test.cc data_dir_test.cc tls_files_test.cc
  LIBS reps_service SQLite::SQLite3
  LABELS service)
target_include_directories(reps_service_unit_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(reps_service_unit_test PRIVATE REPS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The deployed configs against reps-experiment's per-environment defaults (links the offline
# experiment library too: it is what the README's results are measured with).
reps_add_test(reps_deployed_configs_test
  SOURCES deployed_configs_test.cc
  LIBS reps_service reps_experiment
  LABELS service)
target_include_directories(reps_deployed_configs_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(reps_deployed_configs_test
  PRIVATE REPS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

reps_add_test(reps_service_grpc_test
  SOURCES learner_service_test.cc
  LIBS reps_service
  LABELS service)
target_include_directories(reps_service_grpc_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(reps_service_grpc_test PRIVATE REPS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The client library's WatchPolicy against the in-process server.
reps_add_test(reps_client_watch_test
  SOURCES learner_client_watch_test.cc
  LIBS reps_service reps_client
  LABELS service)
target_include_directories(reps_client_watch_test PRIVATE ${PROJECT_SOURCE_DIR})

# reps-server's command line with the fake learner, for the cross-process tests.
add_executable(reps_fake_learner_server fake_server_main.cc)
target_include_directories(reps_fake_learner_server PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(reps_fake_learner_server PRIVATE reps_server_main)

reps_add_test(reps_service_process_test
  SOURCES server_process_test.cc
  LIBS reps_service
  LABELS service)
add_dependencies(reps_service_process_test reps_fake_learner_server)
target_include_directories(reps_service_process_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(reps_service_process_test PRIVATE
  REPS_FAKE_SERVER_PATH="$<TARGET_FILE:reps_fake_learner_server>")

# Learning end to end with the real learner, once server/learner provides the Learner class.
if(TARGET reps_service_learner)
  reps_add_test(reps_service_learning_test
    SOURCES learning_e2e_test.cc
    LIBS reps_service reps_service_learner
    LABELS service
    TIMEOUT 600)
  target_include_directories(reps_service_learning_test PRIVATE ${PROJECT_SOURCE_DIR})
endif()

# The client binaries across processes: reps-sim and reps-cli against reps-server (real learner)
# and the fake-learner server, on free loopback ports.
reps_add_test(reps_client_process_test
  SOURCES client_process_test.cc
  LIBS reps_proto reps_convert
  LABELS service
  TIMEOUT 400)
add_dependencies(reps_client_process_test reps-server reps_fake_learner_server reps-sim reps-cli)
target_include_directories(reps_client_process_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(reps_client_process_test PRIVATE
  REPS_SERVER_PATH="$<TARGET_FILE:reps-server>"
  REPS_FAKE_SERVER_PATH="$<TARGET_FILE:reps_fake_learner_server>"
  REPS_SIM_PATH="$<TARGET_FILE:reps-sim>"
  REPS_CLI_PATH="$<TARGET_FILE:reps-cli>")

# deploy/run-demo.sh refuses counts the binaries would read as "no limit" (exit 2, before
# anything starts; the demo itself is the README's main command, not a test).
add_test(NAME run_demo_script_bad_counts
  COMMAND sh -c "bash '${PROJECT_SOURCE_DIR}/deploy/run-demo.sh' --skip-setup --iterations 0 2>&1; echo \"exit=$?\"; bash '${PROJECT_SOURCE_DIR}/deploy/run-demo.sh' --skip-setup --max-seconds 0 2>&1; echo \"exit=$?\"")
set_tests_properties(run_demo_script_bad_counts PROPERTIES LABELS unit TIMEOUT 30
  PASS_REGULAR_EXPRESSION "--iterations '0' is not a whole number >= 1\nexit=2\n.*--max-seconds '0' is not a whole number >= 1\nexit=2")
# ... an empty --out, and one that cannot be made, before the set-up (before: after the
# packages and the build); a config whose name: line is indented and single-quoted is read
# (before, refused), so the error that follows is --out's.
file(WRITE ${REPS_TEST_TMPDIR}/demo-quoted-name.textproto "  name: 'pendq'\n")
add_test(NAME run_demo_script_checks_out_and_reads_any_name_line
  COMMAND sh -c "bash '${PROJECT_SOURCE_DIR}/deploy/run-demo.sh' --skip-setup --out '' 2>&1; echo \"exit=$?\"; bash '${PROJECT_SOURCE_DIR}/deploy/run-demo.sh' --skip-setup --config '${REPS_TEST_TMPDIR}/demo-quoted-name.textproto' --out /proc/reps-demo 2>&1; echo \"exit=$?\"")
set_tests_properties(run_demo_script_checks_out_and_reads_any_name_line PROPERTIES LABELS unit
  TIMEOUT 30 PASS_REGULAR_EXPRESSION
  "--out needs a value .try --help.\nexit=2\n.*--out '/proc/reps-demo' cannot be created or written\nexit=2")
# A demo whose learning stops short of its target (--max-seconds) fails, saying so (before, it
# exited 0 without a word). About 12 s: 3 s of learning, then the curve and the evaluation.
add_test(NAME run_demo_script_stopped_short_is_a_failure
  COMMAND sh -c "REPS_BUILD_DIR='${CMAKE_BINARY_DIR}' bash '${PROJECT_SOURCE_DIR}/deploy/run-demo.sh' --skip-setup --iterations 30 --workers 2 --max-seconds 3 --out '${REPS_TEST_TMPDIR}/demo-short' 2>&1; echo \"exit=$?\"")
set_tests_properties(run_demo_script_stopped_short_is_a_failure PROPERTIES LABELS service
  TIMEOUT 180 PASS_REGULAR_EXPRESSION
  "run-demo.sh: learning stopped at iteration [0-9]+ of 30 .--max-seconds 3 reached, or the workers stopped.*exit=1")
# The command lines of the manifests never started here (systemd, Kubernetes, Compose) parse with
# the binaries' flags.
add_test(NAME deploy_manifest_flags_parse
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/deploy_manifest_flags_test.sh ${PROJECT_SOURCE_DIR}
    ${PROJECT_BINARY_DIR})
set_tests_properties(deploy_manifest_flags_parse PROPERTIES LABELS service TIMEOUT 60)
# deploy/process-groups.sh, the three scripts' signal and process-group helper, on its own.
add_test(NAME deploy_process_groups_helper
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/process_groups_test.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(deploy_process_groups_helper PROPERTIES LABELS unit TIMEOUT 60)
# A HUP to the demo alone stops the server, workers and watch it started and exits 129 (about 10 s).
add_test(NAME run_demo_script_stops_on_hup
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run_demo_script_signal_test.sh ${PROJECT_SOURCE_DIR}
    ${PROJECT_BINARY_DIR} ${CMAKE_CURRENT_BINARY_DIR}/run-demo-hup)
set_tests_properties(run_demo_script_stops_on_hup PROPERTIES LABELS service TIMEOUT 120)

# deploy/make-secrets.sh: an IPv4 name with a part above 255 is refused before anything is written
# (before, openssl refused it after the folder was made), and a deleted admin.token is written
# again from the tokens file (before, a raw chmod error). Needs openssl, as the script does.
add_test(NAME make_secrets_script_checks_ips_and_restores_a_token_file
  COMMAND sh -c "d='${REPS_TEST_TMPDIR}/make-secrets'; rm -rf \"$d\"; bash '${PROJECT_SOURCE_DIR}/deploy/make-secrets.sh' --out \"$d\" --names 999.1.1.1 2>&1; echo \"exit=$? made=$(test -e \"$d\" && echo yes || echo no)\"; bash '${PROJECT_SOURCE_DIR}/deploy/make-secrets.sh' --out \"$d\" --names learner >/dev/null && rm \"$d/admin.token\" && bash '${PROJECT_SOURCE_DIR}/deploy/make-secrets.sh' --out \"$d\" --names learner 2>&1; echo \"exit=$?\"; grep -q \"$(cat \"$d/admin.token\")\" \"$d/tokens\" && echo same-token; rm -rf \"$d\"")
set_tests_properties(make_secrets_script_checks_ips_and_restores_a_token_file PROPERTIES
  LABELS unit TIMEOUT 60 PASS_REGULAR_EXPRESSION
  "'999.1.1.1' is not an IPv4 address .each part 0..255.\nexit=2 made=no\n.*wrote [^ ]*/admin.token again from [^ ]*/tokens\nexit=0\nsame-token")
