reps_add_benchmark(bench_learner
  SOURCES bench_learner.cc
  LIBS reps_learner reps_sim reps_malloc_tuning)
