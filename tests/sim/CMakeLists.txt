# Sim tests: physics, rewards, rendering, the roll-out loop and the environment factory.
# The whole binary runs in a few seconds; long learning runs belong in scripts, not here.
reps_add_test(reps_sim_test
  SOURCES
    environments_test.cc
    pendulum_test.cc
    puddle_world_test.cc
    reaching_test.cc
    robot_pendulum_test.cc
    rollout_loop_test.cc
  LIBS reps_sim
  LABELS sim)
# The experiment runner: options, protocol, CSV, figures (fast), and one short learning run.
reps_add_test(reps_experiment_test
  SOURCES experiment_test.cc experiment_csv_test.cc experiment_plots_test.cc
  LIBS reps_experiment
  LABELS experiment)
reps_add_test(reps_experiment_learning_test
  SOURCES experiment_learning_test.cc
  LIBS reps_experiment
  LABELS learning)
# The simulator workers' pure parts (layout check, mean-policy evaluation); the workers against
# servers are tested across processes in tests/service/client_process_test.cc.
reps_add_test(reps_sim_worker_test
  SOURCES worker_test.cc
  LIBS reps_sim_worker
  LABELS sim)
# (worker_test.cc also drives the pool against the fake stub of tests/client/rpc_fake_stub.h.)
target_include_directories(reps_sim_worker_test PRIVATE ${PROJECT_SOURCE_DIR})
