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

# reps-experiment as a process: its refusals of bad flags (the message names the flag and the
# value, and the exit status is non-zero), and one tiny run with the sample-based model.
function(reps_experiment_refuses name args regex)
  add_test(NAME ${name}
    COMMAND sh -c "\"$<TARGET_FILE:reps-experiment>\" ${args}; echo \"exit=$?\"")
  set_tests_properties(${name} PROPERTIES LABELS experiment TIMEOUT 60
    PASS_REGULAR_EXPRESSION "${regex}.*exit=[1-9]")
endfunction()
reps_experiment_refuses(reps_experiment_pca_min_ratio_without_pca
  "--env=pendulum --pca_min_ratio=0.001"
  "--pca_min_ratio=0.001 applies only with the PCA projection")
reps_experiment_refuses(reps_experiment_bad_pca_min_ratio "--env=robot --pca_min_ratio=2"
  "pca_min_ratio must be in \\(0, 1\\), got 2")
reps_experiment_refuses(reps_experiment_bad_transition_model "--transition_model=sample"
  "--transition_model 'sample' is not valid; valid: embedding, samples")
reps_experiment_refuses(reps_experiment_samples_need_observed_next
  "--transition_model=samples --value_cv=dual"
  "value_cv = dual needs the embedding's prediction at held-out")
reps_experiment_refuses(reps_experiment_bad_first_trial "--first_trial=-1"
  "first_trial must be in .0, 1000000., got -1")
reps_experiment_refuses(reps_experiment_bad_plot_policy_trial
  "--trials=1 --plot_policy_trial=3 --plot_policy=unused.png"
  "--plot_policy_trial must be -1 or in .0, 0. .the trials run., got 3")
reps_experiment_refuses(reps_experiment_noisy_reference_reaching_only
  "--env=puddle --reference_noise_std=0,5"
  "--reference_noise_std '0,5': only reaching has a noisy reference controller")
reps_experiment_refuses(reps_experiment_bad_policy_features "--policy_features=-1"
  "num_features_policy must be in .1, 100000., got -1")
# An output path that cannot be written is refused before the run (the default protocol, ten
# trials of twenty updates, would outlast the test's 60 s), naming the flag and the path.
reps_experiment_refuses(reps_experiment_unwritable_outputs_before_the_run
  "--env=pendulum --plot=/nonexistent-dir/curve.png"
  "--plot: cannot write '/nonexistent-dir/curve.png': No such file or directory")
reps_experiment_refuses(reps_experiment_unwritable_csv_before_the_run
  "--env=pendulum --csv=/nonexistent-dir/run.csv"
  "--csv: cannot write '/nonexistent-dir/run.csv': No such file or directory")
reps_experiment_refuses(reps_experiment_output_is_a_directory
  "--env=pendulum --csv=/tmp" "--csv: cannot write '/tmp': Is a directory")
reps_experiment_refuses(reps_experiment_outputs_name_one_file
  "--env=pendulum --csv=run.png --plot=./run.png"
  "--csv and --plot name the same file 'run.png'")
# --csv_in runs nothing: the flags of a run are refused with it, named (before, ignored).
reps_experiment_refuses(reps_experiment_csv_in_refuses_the_flags_of_a_run
  "--csv_in=a.csv --plot=a.png --trials=3 --env=reaching"
  "--csv_in plots CSVs and runs nothing, so --env, --trials have no effect here; leave them out")
# ... also at their defaults, and a negated boolean.
reps_experiment_refuses(reps_experiment_csv_in_refuses_run_flags_at_their_defaults
  "--csv_in=a.csv --plot=a.png --trials=10 --env=pendulum --nosearch"
  "--csv_in plots CSVs and runs nothing, so --env, --search, --trials have no effect here")
reps_experiment_refuses(reps_experiment_csv_in_refuses_an_empty_label
  "--csv_in=a.csv,b.csv --labels=rff, --plot=a.png"
  "--labels: label 2 .for b.csv. is empty")
# The reaching policy plot simulates the period of --init=stretched:DT (before, always 0.1 s).
add_test(NAME reps_experiment_reaching_policy_plot_uses_the_init_period
  COMMAND sh -c "\"$<TARGET_FILE:reps-experiment>\" --env=reaching --init=stretched:0.25 \
--trials=1 --iterations=0 --eval_rollouts=5 \
--plot_policy=\"${REPS_TEST_TMPDIR}/reaching-period-policy.png\"; echo \"exit=$?\"")
set_tests_properties(reps_experiment_reaching_policy_plot_uses_the_init_period PROPERTIES
  LABELS experiment TIMEOUT 60
  PASS_REGULAR_EXPRESSION "distance over the last half of 60 steps of 0.25 s without resets.*exit=0")
# A CSV that stops being writable mid-run is said at once; the run goes on, its plots and
# summary are written, and the exit status is 1 (before: all reported only at the end, the plots
# dropped).
add_test(NAME reps_experiment_csv_failure_mid_run_keeps_the_other_outputs
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/experiment_csv_failure_test.sh
    $<TARGET_FILE:reps-experiment> ${CMAKE_CURRENT_BINARY_DIR}/csv-failure)
set_tests_properties(reps_experiment_csv_failure_mid_run_keeps_the_other_outputs PROPERTIES
  LABELS experiment TIMEOUT 120)
# --help gives the exit statuses and --version the program and version (both exit 1 or 0 by
# Abseil's rules; the text is what is checked).
add_test(NAME reps_experiment_help_names_exit_statuses_and_version
  COMMAND sh -c "\"$<TARGET_FILE:reps-experiment>\" --help; \"$<TARGET_FILE:reps-experiment>\" --version")
set_tests_properties(reps_experiment_help_names_exit_statuses_and_version PROPERTIES
  LABELS experiment TIMEOUT 60
  PASS_REGULAR_EXPRESSION "Exit status: 0 every trial ran.*reps-experiment ${PROJECT_VERSION}")
# The per-map feature counts reach the learner: the header names each, and one update runs.
add_test(NAME reps_experiment_per_map_features_smoke
  COMMAND sh -c "\"$<TARGET_FILE:reps-experiment>\" --env=pendulum --trials=1 --iterations=1 \
--features=40 --embedding_features=60 --eval_rollouts=5; echo \"exit=$?\"")
set_tests_properties(reps_experiment_per_map_features_smoke PROPERTIES LABELS experiment
  TIMEOUT 120 PASS_REGULAR_EXPRESSION
  "rff L=40 .V. / 60 .embedding. / 40 .policy.*trial 0 iter 1/1: .*exit=0")
reps_experiment_refuses(reps_experiment_bad_value_feature_draw "--value_feature_draw=sobol"
  "--value_feature_draw .sobol. is not valid; valid: iid, halton")
# The robot's 601 image numbers are far beyond the Halton bases: refused before any roll-out.
reps_experiment_refuses(reps_experiment_halton_too_many_dims
  "--env=robot --embedding_feature_draw=halton --iterations=1 --trials=1"
  "kHaltonPaired needs at most 12 transformed input dims")
# The draws reach the learner: the header names them, and an update runs.
add_test(NAME reps_experiment_halton_smoke
  COMMAND sh -c "\"$<TARGET_FILE:reps-experiment>\" --env=pendulum --trials=1 --iterations=1 \
--features=40 --value_feature_draw=halton --embedding_feature_draw=halton --eval_rollouts=5; \
echo \"exit=$?\"")
set_tests_properties(reps_experiment_halton_smoke PROPERTIES LABELS experiment
  TIMEOUT 120 PASS_REGULAR_EXPRESSION
  "rff L=40 .Halton-paired frequencies: V and embedding.*trial 0 iter 1/1: .*exit=0")
# --method=rff-exact-dual: one update of a tiny run, named in the header; a bad method is refused.
add_test(NAME reps_experiment_rff_exact_dual_smoke
  COMMAND sh -c "\"$<TARGET_FILE:reps-experiment>\" --env=pendulum --trials=1 --iterations=1 \
--features=40 --method=rff-exact-dual --eval_rollouts=5; echo \"exit=$?\"")
set_tests_properties(reps_experiment_rff_exact_dual_smoke PROPERTIES LABELS experiment
  TIMEOUT 120 PASS_REGULAR_EXPRESSION
  "rff-exact-dual L=40, .*trial 0 iter 1/1: .*kl 0[.][0-9]+.*exit=0")
reps_experiment_refuses(reps_experiment_bad_method "--method=kernel"
  "--method 'kernel' is not valid; valid: rff, exact, rff-exact-dual, subsample, nystrom-dual, rbf-grid, spgp, plv, sparse-gp")
# --method=rbf-grid: the grid named in the header and one update on it; a grid too large for
# the state (reaching: 4 state and 2 action dims, 10^6 centres) is refused before any roll-out.
add_test(NAME reps_experiment_rbf_grid_smoke
  COMMAND sh -c "\"$<TARGET_FILE:reps-experiment>\" --env=pendulum --trials=1 --iterations=1 \
--features=40 --method=rbf-grid --grid_points=3 --eval_rollouts=5; echo \"exit=$?\"")
set_tests_properties(reps_experiment_rbf_grid_smoke PROPERTIES LABELS experiment
  TIMEOUT 120 PASS_REGULAR_EXPRESSION
  "rbf-grid 3.2 .V. / 3.3 .embedding. grid centres, policy L=40.*trial 0 iter 1/1: .*kl 0[.][0-9]+.*exit=0")
reps_experiment_refuses(reps_experiment_rbf_grid_too_large "--env=reaching --method=rbf-grid"
  "grid_points = 10 over 4 state and 2 action dims needs 1e[+]06 centres for the embedding's grid, more than 4000")
# --method=subsample: --features transitions per update (the header and the window say so).
add_test(NAME reps_experiment_subsample_smoke
  COMMAND sh -c "\"$<TARGET_FILE:reps-experiment>\" --env=pendulum --trials=1 --iterations=1 \
--features=150 --method=subsample --eval_rollouts=5; echo \"exit=$?\"")
set_tests_properties(reps_experiment_subsample_smoke PROPERTIES LABELS experiment
  TIMEOUT 120 PASS_REGULAR_EXPRESSION
  "subsample of 150 transitions per update.*trial 0 iter 1/1: roll-outs 30, window [0-9]+ transitions .150 sampled: reward.*kl 0[.][0-9]+.*exit=0")
set(samples_smoke_regex
  "embedding none .samples: the observed successors.*trial 0 iter 2/2: .*kl 0[.][0-9]+"
  ".* 2 updates, 0 with an infeasible dual.*exit=0")
string(JOIN "" samples_smoke_regex ${samples_smoke_regex})
add_test(NAME reps_experiment_samples_smoke
  COMMAND sh -c "\"$<TARGET_FILE:reps-experiment>\" --env=reaching --transition_model=samples \
--trials=1 --iterations=2 --features=50 --eval_rollouts=10; echo \"exit=$?\"")
set_tests_properties(reps_experiment_samples_smoke PROPERTIES LABELS experiment TIMEOUT 120
  PASS_REGULAR_EXPRESSION "${samples_smoke_regex}")
# deploy/run-experiments.sh leaves an experiment that failed in the run out of its combined plots
# (a stand-in binary; a second of work).
add_test(NAME run_experiments_script_leaves_failed_runs_out_of_combined_plots
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run_experiments_script_test.sh ${PROJECT_SOURCE_DIR}
    ${CMAKE_CURRENT_BINARY_DIR}/run-experiments-fake)
set_tests_properties(run_experiments_script_leaves_failed_runs_out_of_combined_plots PROPERTIES
  LABELS unit TIMEOUT 60)
