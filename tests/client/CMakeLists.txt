reps_add_test(reps_runtime_test
  SOURCES det_math_test.cc rng_test.cc feature_map_test.cc gaussian_policy_test.cc
    held_draw_policy_test.cc policy_divergence_test.cc
  LIBS reps_runtime LABELS runtime)
reps_add_test(reps_plot_test
  SOURCES plot_axes_test.cc plot_line_plot_test.cc plot_heat_map_test.cc plot_scatter_plot_test.cc
  LIBS reps_plot LABELS plot)
# The learner client (client/rpc) against a fake StubInterface (rpc_fake_stub.h), and its
# reachability notes.
reps_add_test(reps_rpc_client_test
  SOURCES rpc_client_test.cc reachability_notes_test.cc host_port_test.cc text_table_test.cc
    learner_client_channel_test.cc
  LIBS reps_client LABELS client)
target_include_directories(reps_rpc_client_test PRIVATE ${PROJECT_SOURCE_DIR})
