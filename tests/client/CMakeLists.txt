reps_add_test(reps_runtime_test
  SOURCES det_math_test.cc rng_test.cc feature_map_test.cc gaussian_policy_test.cc
  LIBS reps_runtime LABELS runtime)
