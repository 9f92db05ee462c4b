# sim: environments, the roll-out loop, reps-sim and reps-experiment.
# OpenCV (Debian libopencv-dev) renders the puddle world's images and the robot's camera frames.
find_package(OpenCV REQUIRED COMPONENTS core imgproc)

add_library(reps_sim
  environment.cc
  environments.cc
  pendulum.cc
  puddle_world.cc
  reaching.cc
  robot_pendulum.cc
  rollout_loop.cc)
target_link_libraries(reps_sim PUBLIC reps_runtime opencv_core opencv_imgproc absl::synchronization)
target_include_directories(reps_sim SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

# The offline experiment runner of Sec. 3.1 (learner linked directly), its CSV and figures,
# and the reps-experiment binary.
add_library(reps_experiment
  experiment.cc
  experiment_csv.cc
  experiment_plots.cc)
target_link_libraries(reps_experiment PUBLIC reps_sim reps_learner reps_plot)
add_executable(reps-experiment reps_experiment_main.cc)
# The binary (not the library) also links the robot bridge, to register --env=robot.
target_link_libraries(reps-experiment PRIVATE reps_experiment reps_robot_bridge reps_malloc_tuning
  absl::flags absl::flags_parse absl::flags_usage)

# Simulator workers against a learner (sim/worker.h), the mean-policy evaluation, and the
# reps-sim binary.
add_library(reps_sim_worker
  worker.cc
  worker_eval.cc)
target_link_libraries(reps_sim_worker PUBLIC reps_sim reps_client absl::str_format)
add_executable(reps-sim reps_sim_main.cc)
target_link_libraries(reps-sim PRIVATE reps_sim_worker reps_cli_flags
  absl::flags absl::flags_parse absl::flags_usage)
