# server/learner: all NP-REPS maths (no gRPC, no SQLite).
add_library(reps_learner
  learner/linalg.cc
  learner/kernels.cc
  learner/embedding.cc
  learner/dual.cc
  learner/policy_fit.cc)
target_link_libraries(reps_learner PUBLIC reps_runtime)
