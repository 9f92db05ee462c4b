# sim: environments, the roll-out loop, reps-sim and reps-experiment.

add_library(reps_sim
  environment.cc
  pendulum.cc)
target_link_libraries(reps_sim PUBLIC reps_runtime)
