# server/learner: all NP-REPS maths (no gRPC, no SQLite).
add_library(reps_learner
  learner/linalg.cc
  learner/kernels.cc
  learner/embedding.cc
  learner/feature_stats.cc
  learner/dual.cc
  learner/policy_fit.cc
  learner/window.cc
  learner/search.cc
  learner/paths.cc
  learner/feature_path.cc
  learner/kernel_path.cc
  learner/learner.cc)
target_link_libraries(reps_learner PUBLIC reps_runtime Threads::Threads)
