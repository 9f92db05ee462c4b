find_package(GTest REQUIRED)
# One folder of tests per source folder; each owns its CMakeLists.txt.
add_subdirectory(client)
add_subdirectory(server)
add_subdirectory(service)
add_subdirectory(sim)
add_subdirectory(robot_bridge)

# Every binary that takes flags only refuses a stray argument, with its exit status for a bad
# flag (before, all but reps-server dropped it without a word: "--search false" ran with the
# searches on, as the parser takes "--search" as true and leaves "false" over).
foreach(spec "reps-server:2" "reps-sim:2" "reps-robot-bridge:2" "reps-swingup-probe:2"
             "reps-experiment:1")
  string(REPLACE ":" ";" parts "${spec}")
  list(GET parts 0 bin)
  list(GET parts 1 code)
  add_test(NAME ${bin}_refuses_a_stray_argument
    COMMAND sh -c "\"$<TARGET_FILE:${bin}>\" results.csv; echo \"exit=$?\"")
  set_tests_properties(${bin}_refuses_a_stray_argument PROPERTIES LABELS unit TIMEOUT 60
    PASS_REGULAR_EXPRESSION
    "${bin}: unexpected argument 'results.csv': it takes flags only; see --help\nexit=${code}")
endforeach()
add_test(NAME reps_experiment_refuses_a_spaced_boolean_value
  COMMAND sh -c "\"$<TARGET_FILE:reps-experiment>\" --env=pendulum --search false; echo \"exit=$?\"")
set_tests_properties(reps_experiment_refuses_a_spaced_boolean_value PROPERTIES LABELS unit
  TIMEOUT 60 PASS_REGULAR_EXPRESSION
  "unexpected argument 'false': it takes flags only .a boolean flag takes its value as --flag=false, not '--flag false'.; see --help\nexit=1")
if(REPS_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(perf)
endif()
