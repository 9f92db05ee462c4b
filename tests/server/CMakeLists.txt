reps_add_test(reps_learner_test
  SOURCES
    learner/linalg_test.cc
    learner/kernels_test.cc
    learner/dual_test.cc
    learner/embedding_test.cc
    learner/policy_fit_test.cc
    learner/window_test.cc
    learner/feature_stats_test.cc
    learner/nystrom_test.cc
    learner/sparse_policy_test.cc
    learner/search_test.cc
    learner/paths_test.cc
    learner/learner_test.cc
    learner/malloc_tuning_test.cc
  LIBS reps_learner reps_malloc_tuning LABELS learner)
