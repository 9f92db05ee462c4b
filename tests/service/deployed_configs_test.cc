// The service's deployed experiment configs (deploy/experiments/) against the offline
// experiments' defaults (sim/experiment.cc): the README's results table is measured with
// reps-experiment, so a config that learns the same task through the service must ask the
// learner for the same settings, or the service learns something nobody measured. The test
// compares every learner setting that reps-experiment chooses per environment.
#include <dirent.h>

#include <ostream>
#include <set>
#include <string>
#include <vector>

#include "gtest/gtest.h"
#include "server/learner/learner.h"
#include "server/service/experiment_config.h"
#include "sim/experiment.h"

namespace reps {
namespace {

#ifndef REPS_SOURCE_DIR
#error "REPS_SOURCE_DIR must point at the source tree"
#endif

struct Deployed {
  std::string file;  // in deploy/experiments/
  std::string env;   // reps-experiment --env
  std::string init;  // reps-experiment --init
  // The Sec. 3.1 schedule (initial roll-outs, roll-outs per update, window) when the config
  // follows another measured row than reps-experiment's default one; 0: the default's.
  int initial_rollouts = 0, rollouts_per_update = 0, window_rollouts = 0;
  // reps-experiment's --method and --policy_features where the config is not the default run.
  LearnerMethod method = LearnerMethod::kFeatures;
  int policy_features = 0;  // 0: the default's
};

void PrintTo(const Deployed& d, std::ostream* os) { *os << d.file; }

class DeployedConfigTest : public ::testing::TestWithParam<Deployed> {};

TEST_P(DeployedConfigTest, AsksTheLearnerForTheOfflineExperimentsSettings) {
  const Deployed& d = GetParam();
  absl::StatusOr<v1::ExperimentConfig> config =
      LoadExperimentConfigFile(std::string(REPS_SOURCE_DIR) + "/deploy/experiments/" + d.file);
  ASSERT_TRUE(config.ok()) << config.status();
  absl::StatusOr<LearnerOptions> service = ToLearnerOptions(*config);
  ASSERT_TRUE(service.ok()) << service.status();
  absl::StatusOr<ExperimentOptions> offline_experiment = DefaultExperimentOptions(d.env, d.init);
  ASSERT_TRUE(offline_experiment.ok()) << offline_experiment.status();
  LearnerOptions& offline = offline_experiment->learner;
  offline.method = d.method;
  if (d.policy_features > 0) offline.num_features_policy = d.policy_features;
  const LearnerOptions& s = *service;

  EXPECT_EQ(s.state_dim, offline.state_dim);
  EXPECT_EQ(s.periodic, offline.periodic);
  EXPECT_EQ(s.bandwidth_groups, offline.bandwidth_groups);
  EXPECT_DOUBLE_EQ(s.gamma, offline.gamma);
  EXPECT_EQ(s.method, offline.method);
  EXPECT_DOUBLE_EQ(s.epsilon, offline.epsilon);
  EXPECT_EQ(s.num_features_value, offline.num_features_value);
  EXPECT_EQ(s.num_features_embedding, offline.num_features_embedding);
  EXPECT_EQ(s.num_features_policy, offline.num_features_policy);
  EXPECT_EQ(s.value_feature_draw, offline.value_feature_draw);
  EXPECT_EQ(s.embedding_feature_draw, offline.embedding_feature_draw);
  EXPECT_DOUBLE_EQ(s.alpha_l2, offline.alpha_l2);
  EXPECT_EQ(s.pca, offline.pca);
  EXPECT_DOUBLE_EQ(s.value_basis_ratio, offline.value_basis_ratio);
  EXPECT_DOUBLE_EQ(s.update_value_basis_ratio, offline.update_value_basis_ratio);
  EXPECT_EQ(s.hyper.value_bandwidths, offline.hyper.value_bandwidths);
  EXPECT_EQ(s.optimize_embedding, offline.optimize_embedding);
  EXPECT_EQ(s.optimize_value_bandwidths, offline.optimize_value_bandwidths);
  EXPECT_EQ(s.optimize_policy, offline.optimize_policy);
  EXPECT_EQ(s.value_cv, offline.value_cv);
  EXPECT_EQ(s.value_cv_folds, offline.value_cv_folds);
  EXPECT_EQ(s.transition_model, offline.transition_model);
  EXPECT_DOUBLE_EQ(s.search_range, offline.search_range);
  EXPECT_EQ(s.policy_noise_in_sample, offline.policy_noise_in_sample) << d.file;
  EXPECT_EQ(s.value_range_from_window, offline.value_range_from_window) << d.file;
  EXPECT_DOUBLE_EQ(s.max_policy_prior_half_ranges, offline.max_policy_prior_half_ranges);
  EXPECT_EQ(s.max_exact_transitions, offline.max_exact_transitions);
  EXPECT_EQ(s.action_bounds.low, offline.action_bounds.low);
  EXPECT_EQ(s.action_bounds.high, offline.action_bounds.high);
  EXPECT_EQ(s.hyper.action_bandwidths, offline.hyper.action_bandwidths);
  EXPECT_EQ(s.hyper.policy_bandwidths, offline.hyper.policy_bandwidths);
  EXPECT_EQ(s.hyper.embedding_state_bandwidths, offline.hyper.embedding_state_bandwidths);
  EXPECT_DOUBLE_EQ(s.hyper.embedding_regularizer, offline.hyper.embedding_regularizer);
  EXPECT_DOUBLE_EQ(s.hyper.policy_prior_variance, offline.hyper.policy_prior_variance);
  EXPECT_DOUBLE_EQ(s.hyper.policy_noise_variance, offline.hyper.policy_noise_variance);
  EXPECT_EQ(s.optimize_policy_bandwidths, offline.optimize_policy_bandwidths);
  EXPECT_EQ(s.separate_embedding_state_bandwidths, offline.separate_embedding_state_bandwidths);
  EXPECT_EQ(s.value_cv_scored_folds, offline.value_cv_scored_folds);
  EXPECT_EQ(s.value_cv_by_transition, offline.value_cv_by_transition);
  EXPECT_EQ(s.value_basis_components, offline.value_basis_components);
  EXPECT_DOUBLE_EQ(s.pca_min_ratio, offline.pca_min_ratio);
  EXPECT_EQ(s.fit_policy_to_draws, offline.fit_policy_to_draws);
  EXPECT_EQ(s.censored_policy_cv, offline.censored_policy_cv);
  EXPECT_EQ(s.policy_cv_weighted_noise, offline.policy_cv_weighted_noise);
  EXPECT_EQ(s.search_sweeps, offline.search_sweeps);
  EXPECT_DOUBLE_EQ(s.search_step_limit, offline.search_step_limit);
  EXPECT_DOUBLE_EQ(s.max_periodic_bandwidth, offline.max_periodic_bandwidth);
  EXPECT_DOUBLE_EQ(s.max_action_bandwidth_half_ranges, offline.max_action_bandwidth_half_ranges);
  EXPECT_DOUBLE_EQ(s.min_policy_noise_variance, offline.min_policy_noise_variance);

  // The exploratory policy and the Sec. 3.1 schedule.
  EXPECT_DOUBLE_EQ(config->exploration_std(), offline_experiment->exploration_std);
  const bool held = DefaultExploration(d.env, offline_experiment->init) == "held";
  EXPECT_EQ(config->exploration_hold_steps() > 1, held) << d.file;
  if (held) {
    EXPECT_EQ(static_cast<int>(config->exploration_hold_steps()),
              ExplorationHold(*offline_experiment));
  }
  const ExperimentOptions& e = *offline_experiment;
  EXPECT_EQ(static_cast<int>(config->initial_rollouts()),
            d.initial_rollouts > 0 ? d.initial_rollouts : e.initial_rollouts);
  EXPECT_EQ(static_cast<int>(config->rollouts_per_update()),
            d.rollouts_per_update > 0 ? d.rollouts_per_update : e.rollouts_per_iteration);
  EXPECT_EQ(static_cast<int>(config->window_rollouts()),
            d.window_rollouts > 0 ? d.window_rollouts : e.window_rollouts);
}

// Every file in deploy/experiments/ is compared above or left out on purpose below.
TEST(DeployedConfigFilesTest, EveryDeployedConfigIsComparedOrNamedAsAnException) {
  const std::set<std::string> compared = {"pendulum.textproto", "pendulum-down.textproto",
                                          "pendulum-exact-dual.textproto", "reaching.textproto",
                                          "puddle.textproto"};
  const std::set<std::string> exceptions = {"pendulum-demo.textproto", "robot-joints.textproto",
                                            "robot-vision.textproto"};
  const std::string dir = std::string(REPS_SOURCE_DIR) + "/deploy/experiments";
  DIR* d = opendir(dir.c_str());
  ASSERT_NE(d, nullptr) << dir;
  int seen = 0;
  while (dirent* e = readdir(d)) {
    const std::string name = e->d_name;
    if (name.size() < 10 || name.substr(name.size() - 10) != ".textproto") continue;
    ++seen;
    EXPECT_TRUE(compared.count(name) + exceptions.count(name) == 1)
        << name << " is neither compared with reps-experiment's settings nor an exception";
  }
  closedir(d);
  EXPECT_EQ(seen, static_cast<int>(compared.size() + exceptions.size()));
}

// Left out on purpose: pendulum-demo.textproto fixes V's bandwidths for the demo (its own test
// in experiment_config_test.cc says how it differs from pendulum.textproto), and the robot
// configs are learned by reps-robot-bridge, whose settings are the paper's Sec. 3.8 ones
// (tested in experiment_config_test.cc). The puddle config runs the paper's Sec. 3.6 schedule,
// the table's second puddle row.
INSTANTIATE_TEST_SUITE_P(
    Deploy, DeployedConfigTest,
    ::testing::Values(Deployed{"pendulum.textproto", "pendulum", "uniform"},
                      Deployed{"pendulum-down.textproto", "pendulum", "down"},
                      Deployed{"pendulum-exact-dual.textproto", "pendulum", "uniform", 0, 0, 0,
                               LearnerMethod::kFeaturesExactDual, 1500},
                      Deployed{"reaching.textproto", "reaching", ""},
                      Deployed{"puddle.textproto", "puddle", "", 60, 20, 60}),
    [](const ::testing::TestParamInfo<Deployed>& info) {
      std::string name = info.param.file.substr(0, info.param.file.find('.'));
      for (char& c : name) {
        if (c == '-') c = '_';
      }
      return name;
    });

}  // namespace
}  // namespace reps
