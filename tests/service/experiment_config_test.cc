#include "server/service/experiment_config.h"

#include <dirent.h>

#include <limits>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

#ifndef REPS_SOURCE_DIR
#error "REPS_SOURCE_DIR must point at the source tree"
#endif

std::vector<std::string> ExperimentFiles() {
  const std::string dir = std::string(REPS_SOURCE_DIR) + "/deploy/experiments";
  std::vector<std::string> files;
  DIR* d = opendir(dir.c_str());
  if (d == nullptr) return files;
  while (dirent* e = readdir(d)) {
    const std::string name = e->d_name;
    if (name.size() > 10 && name.substr(name.size() - 10) == ".textproto") {
      files.push_back(dir + "/" + name);
    }
  }
  closedir(d);
  return files;
}

v1::ExperimentConfig Minimal() {
  v1::ExperimentConfig c;
  c.set_name("toy");
  c.mutable_observation()->set_dim(2);
  c.mutable_observation()->add_periodic_dims(0);
  c.mutable_action_bounds()->add_low(-1);
  c.mutable_action_bounds()->add_high(1);
  c.set_gamma(0.9);
  c.set_epsilon(0.5);
  c.set_exploration_std(1.0);
  return c;
}

TEST(ExperimentConfigTest, EveryDeployedConfigParsesAndValidates) {
  const std::vector<std::string> files = ExperimentFiles();
  ASSERT_GE(files.size(), 4u) << "deploy/experiments should hold pendulum, reaching, puddle, robot";
  for (const std::string& f : files) {
    SCOPED_TRACE(f);
    absl::StatusOr<v1::ExperimentConfig> c = LoadExperimentConfigFile(f);
    ASSERT_TRUE(c.ok()) << c.status();
    absl::Status s = ValidateExperimentConfig(*c);
    EXPECT_TRUE(s.ok()) << s;
    absl::StatusOr<LearnerOptions> o = ToLearnerOptions(*c);
    ASSERT_TRUE(o.ok()) << o.status();
    EXPECT_EQ(o->state_dim, static_cast<int>(c->observation().dim()));
    EXPECT_EQ(o->bandwidth_groups.size(), c->observation().dim());
  }
}

// The demo's config is the paper's pendulum with V's bandwidths fixed; nothing else changed but
// the hyper block, which drops pendulum.textproto's two settings for V's search and the noise
// (in-sample noise was measured as a gain only with V searched in the window's range, README).
TEST(ExperimentConfigTest, TheDemoPendulumDiffersOnlyInTheValueBandwidths) {
  const std::string dir = std::string(REPS_SOURCE_DIR) + "/deploy/experiments/";
  absl::StatusOr<v1::ExperimentConfig> paper = LoadExperimentConfigFile(dir + "pendulum.textproto");
  absl::StatusOr<v1::ExperimentConfig> demo =
      LoadExperimentConfigFile(dir + "pendulum-demo.textproto");
  ASSERT_TRUE(paper.ok()) << paper.status();
  ASSERT_TRUE(demo.ok()) << demo.status();
  EXPECT_EQ(demo->name(), "pendulum");  // the README's commands name it so
  absl::StatusOr<LearnerOptions> d = ToLearnerOptions(*demo);
  ASSERT_TRUE(d.ok()) << d.status();
  EXPECT_EQ(d->hyper.value_bandwidths, (std::vector<double>{0.5, 3.0}));
  EXPECT_FALSE(d->optimize_value_bandwidths);
  EXPECT_TRUE(d->optimize_embedding);
  EXPECT_TRUE(d->optimize_policy);
  EXPECT_FALSE(d->policy_noise_in_sample);
  absl::StatusOr<LearnerOptions> p = ToLearnerOptions(*paper);
  ASSERT_TRUE(p.ok()) << p.status();
  EXPECT_TRUE(p->policy_noise_in_sample);
  EXPECT_TRUE(p->value_range_from_window);
  v1::ExperimentConfig a = *paper, b = *demo;
  a.clear_hyper();
  b.clear_hyper();
  a.clear_description();
  b.clear_description();
  EXPECT_EQ(a.SerializeAsString(), b.SerializeAsString());
}

TEST(ExperimentConfigTest, DeployedConfigsMatchThePaper) {
  const std::string dir = std::string(REPS_SOURCE_DIR) + "/deploy/experiments/";
  absl::StatusOr<v1::ExperimentConfig> pendulum = LoadExperimentConfigFile(dir + "pendulum.textproto");
  ASSERT_TRUE(pendulum.ok()) << pendulum.status();
  absl::StatusOr<LearnerOptions> p = ToLearnerOptions(*pendulum);
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->state_dim, 2);
  EXPECT_EQ(p->periodic, (std::vector<bool>{true, false}));
  EXPECT_DOUBLE_EQ(p->action_bounds.high(0), 30.0);
  EXPECT_DOUBLE_EQ(p->gamma, 0.98);
  EXPECT_DOUBLE_EQ(p->epsilon, 0.5);
  EXPECT_EQ(p->num_features_policy, 500);
  // The paper's iid frequencies (Halton-paired ones measured no better, README).
  EXPECT_EQ(p->value_feature_draw, FeatureDraw::kIid);
  EXPECT_EQ(p->embedding_feature_draw, FeatureDraw::kIid);
  EXPECT_EQ(pendulum->window_rollouts(), 30u);
  EXPECT_EQ(pendulum->rollouts_per_update(), 10u);
  EXPECT_EQ(pendulum->initial_rollouts(), 30u);

  absl::StatusOr<v1::ExperimentConfig> puddle = LoadExperimentConfigFile(dir + "puddle.textproto");
  ASSERT_TRUE(puddle.ok()) << puddle.status();
  absl::StatusOr<LearnerOptions> q = ToLearnerOptions(*puddle);
  ASSERT_TRUE(q.ok());
  EXPECT_EQ(q->state_dim, 400);
  EXPECT_EQ(NumBandwidthGroups(*puddle), 1);
  EXPECT_DOUBLE_EQ(q->alpha_l2, 1e-9);
  EXPECT_TRUE(q->hyper.value_bandwidths.empty());  // searched: see puddle.textproto
  EXPECT_TRUE(q->optimize_value_bandwidths);
  EXPECT_TRUE(q->optimize_policy);

  absl::StatusOr<v1::ExperimentConfig> robot = LoadExperimentConfigFile(dir + "robot-vision.textproto");
  ASSERT_TRUE(robot.ok()) << robot.status();
  absl::StatusOr<LearnerOptions> r = ToLearnerOptions(*robot);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->state_dim, 601);
  EXPECT_EQ(r->bandwidth_groups[0], 0);
  EXPECT_EQ(r->bandwidth_groups[299], 0);
  EXPECT_EQ(r->bandwidth_groups[300], 1);
  EXPECT_EQ(r->bandwidth_groups[600], 2);
  EXPECT_EQ(r->num_features_value, 1000);
  EXPECT_DOUBLE_EQ(r->epsilon, 0.8);
  EXPECT_TRUE(r->pca);
  EXPECT_EQ(r->hyper.value_bandwidths, (std::vector<double>{0.5, 1.4, 4.0}));
  EXPECT_EQ(robot->fixed_rollout_steps(), 50u);
  EXPECT_DOUBLE_EQ(r->gamma, 0.98);
}

TEST(ExperimentConfigTest, DefaultsFillZeros) {
  const v1::ExperimentConfig c = WithDefaults(Minimal());
  EXPECT_EQ(c.method(), v1::METHOD_FOURIER_FEATURES);
  EXPECT_EQ(c.features().value(), 500u);
  EXPECT_EQ(c.window_rollouts(), 30u);
  EXPECT_EQ(c.rollouts_per_update(), 10u);
  EXPECT_EQ(c.initial_rollouts(), 30u);
  EXPECT_EQ(c.max_rollout_steps(), 2000u);
  EXPECT_TRUE(c.hyper().optimize_embedding());
  EXPECT_TRUE(c.hyper().optimize_policy());
  EXPECT_TRUE(c.hyper().optimize_value_bandwidths());
  EXPECT_EQ(static_cast<int>(c.hyper().search_sweeps()), LearnerOptions().search_sweeps);
  EXPECT_EQ(static_cast<int>(c.hyper().value_cv_folds()), LearnerOptions().value_cv_folds);
  EXPECT_EQ(c.value_basis_ratio(), LearnerOptions().value_basis_ratio);
  EXPECT_EQ(c.update_value_basis_ratio(), LearnerOptions().update_value_basis_ratio);
  EXPECT_EQ(c.max_policy_prior_half_ranges(), LearnerOptions().max_policy_prior_half_ranges);
  EXPECT_EQ(static_cast<int>(c.max_exact_transitions()), LearnerOptions().max_exact_transitions);
  EXPECT_EQ(c.pca().min_ratio(), LearnerOptions().pca_min_ratio);
  EXPECT_EQ(c.transition_model(), v1::TRANSITION_MODEL_EMBEDDING);
  EXPECT_EQ(c.features().value_draw(), v1::FEATURE_DRAW_IID);
  EXPECT_EQ(c.features().embedding_draw(), v1::FEATURE_DRAW_IID);
  EXPECT_TRUE(ValidateExperimentConfig(c).ok());
}

TEST(ExperimentConfigTest, AnExplicitZeroTurnsTheFineUpdateBasisAndThePriorCapOff) {
  // proto3 presence: unset takes the learner's defaults, 0 is "off", a value is passed on.
  v1::ExperimentConfig c = Minimal();
  absl::StatusOr<LearnerOptions> unset = ToLearnerOptions(c);
  ASSERT_TRUE(unset.ok()) << unset.status();
  EXPECT_GT(unset->update_value_basis_ratio, 0.0);
  EXPECT_GT(unset->max_policy_prior_half_ranges, 0.0);
  c.set_update_value_basis_ratio(0.0);
  c.set_max_policy_prior_half_ranges(0.0);
  absl::StatusOr<LearnerOptions> off = ToLearnerOptions(c);
  ASSERT_TRUE(off.ok()) << off.status();
  EXPECT_EQ(off->update_value_basis_ratio, 0.0);
  EXPECT_EQ(off->max_policy_prior_half_ranges, 0.0);
  c.set_update_value_basis_ratio(1e-8);
  c.set_max_policy_prior_half_ranges(2.5);
  absl::StatusOr<LearnerOptions> set = ToLearnerOptions(c);
  ASSERT_TRUE(set.ok()) << set.status();
  EXPECT_EQ(set->update_value_basis_ratio, 1e-8);
  EXPECT_EQ(set->max_policy_prior_half_ranges, 2.5);
  EXPECT_TRUE(ValidateExperimentConfig(c).ok());
}

TEST(ExperimentConfigTest, ValueCvFoldsReachTheLearner) {
  v1::ExperimentConfig c = Minimal();
  absl::StatusOr<LearnerOptions> unset = ToLearnerOptions(c);
  ASSERT_TRUE(unset.ok()) << unset.status();
  EXPECT_EQ(unset->value_cv_folds, LearnerOptions().value_cv_folds);
  // Not the default, so the check fails if the field is not mapped.
  ASSERT_NE(LearnerOptions().value_cv_folds, 7);
  c.mutable_hyper()->set_value_cv_folds(7);
  absl::StatusOr<LearnerOptions> set = ToLearnerOptions(c);
  ASSERT_TRUE(set.ok()) << set.status();
  EXPECT_EQ(set->value_cv_folds, 7);
  EXPECT_TRUE(ValidateExperimentConfig(c).ok());
  // Scored folds: unset takes the learner's default, a value (0 included: all) is passed on.
  EXPECT_EQ(unset->value_cv_scored_folds, LearnerOptions().value_cv_scored_folds);
  for (int m : {3, 0}) {
    c.mutable_hyper()->set_value_cv_scored_folds(m);
    absl::StatusOr<LearnerOptions> scored = ToLearnerOptions(c);
    ASSERT_TRUE(scored.ok()) << scored.status();
    EXPECT_EQ(scored->value_cv_scored_folds, m);
  }
}

TEST(ExperimentConfigTest, SearchRangeReachesTheLearnerAndIsFilledIn) {
  v1::ExperimentConfig c = Minimal();
  absl::StatusOr<LearnerOptions> unset = ToLearnerOptions(c);
  ASSERT_TRUE(unset.ok()) << unset.status();
  EXPECT_EQ(unset->search_range, LearnerOptions().search_range);
  ASSERT_NE(LearnerOptions().search_range, 10.0);
  c.mutable_hyper()->set_search_range(10.0);
  absl::StatusOr<LearnerOptions> set = ToLearnerOptions(c);
  ASSERT_TRUE(set.ok()) << set.status();
  EXPECT_EQ(set->search_range, 10.0);
  EXPECT_TRUE(ValidateExperimentConfig(c).ok());
  // Created without it, the stored config names the default it learns with.
  const v1::ExperimentConfig filled = WithDefaults(Minimal());
  EXPECT_TRUE(filled.hyper().has_search_range());
  EXPECT_EQ(filled.hyper().search_range(), LearnerOptions().search_range);
}

TEST(ExperimentConfigTest, OnOffHyperOptionsReachTheLearnerAndAreFilledIn) {
  // hyper.policy_noise_in_sample and hyper.value_range_from_window: unset gives the learner's
  // default, set gives the value, and a created config names the default it learns with.
  struct Switch {
    const char* name;
    void (*set)(v1::HyperParameterSettings*, bool);
    bool (*has)(const v1::HyperParameterSettings&);
    bool (*get)(const v1::HyperParameterSettings&);
    bool LearnerOptions::*field;
  };
  const Switch switches[] = {
      {"policy_noise_in_sample",
       [](v1::HyperParameterSettings* h, bool v) { h->set_policy_noise_in_sample(v); },
       [](const v1::HyperParameterSettings& h) { return h.has_policy_noise_in_sample(); },
       [](const v1::HyperParameterSettings& h) { return h.policy_noise_in_sample(); },
       &LearnerOptions::policy_noise_in_sample},
      {"value_range_from_window",
       [](v1::HyperParameterSettings* h, bool v) { h->set_value_range_from_window(v); },
       [](const v1::HyperParameterSettings& h) { return h.has_value_range_from_window(); },
       [](const v1::HyperParameterSettings& h) { return h.value_range_from_window(); },
       &LearnerOptions::value_range_from_window},
  };
  for (const Switch& sw : switches) {
    const bool def = LearnerOptions().*sw.field;
    v1::ExperimentConfig c = Minimal();
    absl::StatusOr<LearnerOptions> unset = ToLearnerOptions(c);
    ASSERT_TRUE(unset.ok()) << unset.status();
    EXPECT_EQ((*unset).*sw.field, def) << sw.name;
    sw.set(c.mutable_hyper(), !def);
    absl::StatusOr<LearnerOptions> set = ToLearnerOptions(c);
    ASSERT_TRUE(set.ok()) << set.status();
    EXPECT_EQ((*set).*sw.field, !def) << sw.name;
    const v1::ExperimentConfig filled = WithDefaults(Minimal());
    EXPECT_TRUE(sw.has(filled.hyper())) << sw.name;
    EXPECT_EQ(sw.get(filled.hyper()), def) << sw.name;
  }
}

TEST(ExperimentConfigTest, TransitionModelReachesTheLearner) {
  v1::ExperimentConfig c = Minimal();
  absl::StatusOr<LearnerOptions> unset = ToLearnerOptions(c);
  ASSERT_TRUE(unset.ok()) << unset.status();
  EXPECT_EQ(unset->transition_model, TransitionModel::kEmbedding);
  c.set_transition_model(v1::TRANSITION_MODEL_SAMPLES);
  absl::StatusOr<LearnerOptions> set = ToLearnerOptions(c);
  ASSERT_TRUE(set.ok()) << set.status();
  EXPECT_EQ(set->transition_model, TransitionModel::kSamples);
  EXPECT_TRUE(ValidateExperimentConfig(c).ok());
}

TEST(ExperimentConfigTest, MethodsReachTheLearner) {
  v1::ExperimentConfig c = Minimal();
  for (const auto& [method, expected] :
       {std::pair{v1::METHOD_UNSPECIFIED, LearnerMethod::kFeatures},
        std::pair{v1::METHOD_FOURIER_FEATURES, LearnerMethod::kFeatures},
        std::pair{v1::METHOD_EXACT, LearnerMethod::kExact},
        std::pair{v1::METHOD_FEATURES_EXACT_DUAL, LearnerMethod::kFeaturesExactDual}}) {
    c.set_method(method);
    absl::StatusOr<LearnerOptions> o = ToLearnerOptions(c);
    ASSERT_TRUE(o.ok()) << o.status();
    EXPECT_EQ(o->method, expected) << v1::Method_Name(method);
    EXPECT_TRUE(ValidateExperimentConfig(c).ok()) << v1::Method_Name(method);
  }
  c.set_method(v1::METHOD_FEATURES_EXACT_DUAL);
  c.mutable_pca()->set_enabled(true);
  const absl::Status st = ValidateExperimentConfig(c);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(st.message()),
              HasSubstr("method is METHOD_FEATURES_EXACT_DUAL, which needs pca.enabled false"));
}

TEST(ExperimentConfigTest, TheExactMethodsRefuseAnExpectedWindowAboveTheirCap) {
  // gamma 0.9: roll-outs of 10 +- 9.5 steps (the 2000-step cap hardly cuts them), so 348 of
  // them are 3480 +- 177 transitions, whose mean + 3 sd (4011) is above the default cap 4000.
  v1::ExperimentConfig c = Minimal();
  c.set_window_rollouts(348);
  c.set_rollouts_per_update(10);
  EXPECT_TRUE(ValidateExperimentConfig(c).ok()) << "METHOD_FOURIER_FEATURES: no cap";
  for (v1::Method m : {v1::METHOD_EXACT, v1::METHOD_FEATURES_EXACT_DUAL}) {
    c.set_method(m);
    const absl::Status st = ValidateExperimentConfig(c);
    EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument) << v1::Method_Name(m);
    EXPECT_THAT(std::string(st.message()),
                HasSubstr(absl::StrCat("window_rollouts is 348: 3480 +- 177 transitions per window "
                                       "(roll-outs of 10.0 +- 9.5 steps from gamma 0.9 and "
                                       "max_rollout_steps 2000), whose mean + 3 sd, 4011, is "
                                       "more than max_exact_transitions (4000): ",
                                       v1::Method_Name(m))));
  }
  c.set_window_rollouts(347);  // mean + 3 sd: 4000, at the cap
  EXPECT_TRUE(ValidateExperimentConfig(c).ok());
  c.set_fixed_rollout_steps(12);  // exactly 4164 transitions, whatever gamma says
  EXPECT_THAT(std::string(ValidateExperimentConfig(c).message()),
              HasSubstr("4164 +- 0 transitions per window (fixed_rollout_steps 12), whose mean "
                        "+ 3 sd, 4164, is more than"));
  c.set_max_exact_transitions(3000000000u);
  EXPECT_THAT(std::string(ValidateExperimentConfig(c).message()),
              HasSubstr("max_exact_transitions is 3000000000; expected 0 (no cap) or at most "
                        "2147483647"));
  c.set_max_exact_transitions(0);  // no cap
  EXPECT_TRUE(ValidateExperimentConfig(c).ok());
  c.set_max_exact_transitions(5000);
  EXPECT_TRUE(ValidateExperimentConfig(c).ok());
  absl::StatusOr<LearnerOptions> o = ToLearnerOptions(c);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->max_exact_transitions, 5000);
  c.clear_max_exact_transitions();
  EXPECT_EQ(WithDefaults(c).max_exact_transitions(),
            static_cast<uint32_t>(LearnerOptions().max_exact_transitions));
}

TEST(ExperimentConfigTest, FeatureDrawsReachTheLearner) {
  v1::ExperimentConfig c = Minimal();
  absl::StatusOr<LearnerOptions> unset = ToLearnerOptions(c);
  ASSERT_TRUE(unset.ok()) << unset.status();
  EXPECT_EQ(unset->value_feature_draw, FeatureDraw::kIid);
  EXPECT_EQ(unset->embedding_feature_draw, FeatureDraw::kIid);
  for (int which = 0; which < 2; ++which) {
    v1::ExperimentConfig one = c;
    if (which == 0) {
      one.mutable_features()->set_value_draw(v1::FEATURE_DRAW_HALTON_PAIRED);
    } else {
      one.mutable_features()->set_embedding_draw(v1::FEATURE_DRAW_HALTON_PAIRED);
    }
    absl::StatusOr<LearnerOptions> set = ToLearnerOptions(one);
    ASSERT_TRUE(set.ok()) << set.status();
    EXPECT_EQ(set->value_feature_draw, which == 0 ? FeatureDraw::kHaltonPaired : FeatureDraw::kIid);
    EXPECT_EQ(set->embedding_feature_draw,
              which == 1 ? FeatureDraw::kHaltonPaired : FeatureDraw::kIid);
  }
}

TEST(ExperimentConfigTest, HaltonDrawsNeedFewDims) {
  // 10 dims with one periodic: V's map has 11 transformed dims, the embedding's 12 with one
  // action (the limit) and 13 with two.
  v1::ExperimentConfig c = Minimal();
  c.mutable_observation()->set_dim(10);
  c.mutable_features()->set_value_draw(v1::FEATURE_DRAW_HALTON_PAIRED);
  c.mutable_features()->set_embedding_draw(v1::FEATURE_DRAW_HALTON_PAIRED);
  EXPECT_TRUE(ValidateExperimentConfig(c).ok()) << ValidateExperimentConfig(c);
  c.mutable_action_bounds()->add_low(-1);
  c.mutable_action_bounds()->add_high(1);
  EXPECT_THAT(std::string(ValidateExperimentConfig(c).message()),
              HasSubstr("features.embedding_draw is FEATURE_DRAW_HALTON_PAIRED, which needs at "
                        "most 12 transformed input dims; this map has 13"));
}

struct BadCase {
  const char* what;
  void (*mutate)(v1::ExperimentConfig*);
  const char* expected;
};

TEST(ExperimentConfigTest, RejectsBadFieldsNamingThem) {
  const BadCase cases[] = {
      {"name", [](v1::ExperimentConfig* c) { c->set_name("Bad Name"); }, "name 'Bad Name'"},
      {"empty name", [](v1::ExperimentConfig* c) { c->clear_name(); }, "name ''"},
      {"dim", [](v1::ExperimentConfig* c) { c->mutable_observation()->set_dim(0); },
       "observation.dim is 0"},
      {"periodic", [](v1::ExperimentConfig* c) { c->mutable_observation()->add_periodic_dims(5); },
       "observation.periodic_dims[1] is 5"},
      {"groups",
       [](v1::ExperimentConfig* c) { c->mutable_observation()->add_bandwidth_group(0); },
       "observation.bandwidth_group has 1 entries"},
      {"group sizes",
       [](v1::ExperimentConfig* c) { c->mutable_observation()->add_group_sizes(3); },
       "observation.group_sizes sum to 3"},
      {"bounds", [](v1::ExperimentConfig* c) { c->mutable_action_bounds()->set_low(0, 2); },
       "action_bounds[0] is [2, 1]"},
      {"bounds count", [](v1::ExperimentConfig* c) { c->mutable_action_bounds()->add_low(0); },
       "action_bounds.high has 1 entries; expected 2"},
      {"gamma", [](v1::ExperimentConfig* c) { c->set_gamma(1.5); }, "gamma is 1.5"},
      {"gamma unset", [](v1::ExperimentConfig* c) { c->clear_gamma(); }, "gamma is 0"},
      {"epsilon", [](v1::ExperimentConfig* c) { c->set_epsilon(-1); }, "epsilon is -1"},
      {"l2", [](v1::ExperimentConfig* c) { c->set_l2(-1e-3); }, "l2 is -0.001"},
      {"features",
       [](v1::ExperimentConfig* c) { c->mutable_features()->set_policy(100000); },
       "features.policy is 100000"},
      {"value draw",
       [](v1::ExperimentConfig* c) {
         c->mutable_features()->set_value_draw(static_cast<v1::FeatureDraw>(9));
       },
       "features.value_draw is 9; unknown"},
      {"embedding draw",
       [](v1::ExperimentConfig* c) {
         c->mutable_features()->set_embedding_draw(static_cast<v1::FeatureDraw>(-1));
       },
       "features.embedding_draw is -1; unknown"},
      {"value bandwidths",
       [](v1::ExperimentConfig* c) { c->mutable_hyper()->add_value_bandwidths(1.0); },
       "hyper.value_bandwidths has 1 entries; expected 0 or 2"},
      {"fixed bandwidth",
       [](v1::ExperimentConfig* c) {
         c->mutable_hyper()->add_value_bandwidths(0.5);
         c->mutable_hyper()->add_value_bandwidths(-1);
         c->mutable_hyper()->set_optimize_value_bandwidths(false);
       },
       "hyper.value_bandwidths[1] is -1"},
      {"window", [](v1::ExperimentConfig* c) { c->set_window_rollouts(1); },
       "window_rollouts is 1"},
      {"per update", [](v1::ExperimentConfig* c) { c->set_rollouts_per_update(31); },
       "rollouts_per_update is 31"},
      {"initial", [](v1::ExperimentConfig* c) { c->set_initial_rollouts(1); },
       "initial_rollouts is 1"},
      {"exploration", [](v1::ExperimentConfig* c) { c->clear_exploration_std(); },
       "exploration_std is 0"},
      {"fixed length", [](v1::ExperimentConfig* c) { c->set_fixed_rollout_steps(5000); },
       "fixed_rollout_steps is 5000"},
      {"hold", [](v1::ExperimentConfig* c) { c->set_exploration_hold_steps(5000); },
       "exploration_hold_steps is 5000; expected <= max_rollout_steps"},
      {"pca", [](v1::ExperimentConfig* c) { c->mutable_pca()->set_min_ratio(2); },
       "pca.min_ratio is 2"},
      // The learner's own ranges (before, the server took 1 and 50, the learner refused them).
      {"pca 1", [](v1::ExperimentConfig* c) { c->mutable_pca()->set_min_ratio(1); },
       "pca.min_ratio is 1; expected a value in (0, 1)"},
      {"sweeps", [](v1::ExperimentConfig* c) { c->mutable_hyper()->set_search_sweeps(50); },
       "hyper.search_sweeps is 50; expected 1..10"},
      // A variance that is not a positive finite double (before: "GaussianPolicy.noise_variance").
      {"exploration square", [](v1::ExperimentConfig* c) { c->set_exploration_std(1e300); },
       "exploration_std is 1e+300; its square, a policy's noise variance, is not a finite double"},
      {"exploration tiny", [](v1::ExperimentConfig* c) { c->set_exploration_std(1e-300); },
       "exploration_std is 1e-300; its square, a policy's noise variance, is 0"},
      {"value basis", [](v1::ExperimentConfig* c) { c->set_value_basis_ratio(1.5); },
       "value_basis_ratio is 1.5"},
      {"update basis", [](v1::ExperimentConfig* c) { c->set_update_value_basis_ratio(-1e-3); },
       "update_value_basis_ratio is -0.001; expected 0 (off) or a value in (0, 1)"},
      {"update basis 1", [](v1::ExperimentConfig* c) { c->set_update_value_basis_ratio(1); },
       "update_value_basis_ratio is 1;"},
      {"prior cap", [](v1::ExperimentConfig* c) { c->set_max_policy_prior_half_ranges(-2); },
       "max_policy_prior_half_ranges is -2"},
      {"prior cap inf",
       [](v1::ExperimentConfig* c) {
         c->set_max_policy_prior_half_ranges(std::numeric_limits<double>::infinity());
       },
       "max_policy_prior_half_ranges is inf"},
      {"search range", [](v1::ExperimentConfig* c) { c->mutable_hyper()->set_search_range(1); },
       "hyper.search_range is 1; expected > 1 and <= 1000"},
      {"keep", [](v1::ExperimentConfig* c) { c->set_keep_rollout_data(5); },
       "keep_rollout_data is 5"},
      {"transition model",
       [](v1::ExperimentConfig* c) {
         c->set_transition_model(static_cast<v1::TransitionModel>(9));
       },
       "transition_model is 9; unknown (1: embedding, 2: samples)"},
      {"one V fold", [](v1::ExperimentConfig* c) { c->mutable_hyper()->set_value_cv_folds(1); },
       "hyper.value_cv_folds is 1; expected 2..100"},
      {"many V folds",
       [](v1::ExperimentConfig* c) { c->mutable_hyper()->set_value_cv_folds(101); },
       "hyper.value_cv_folds is 101; expected 2..100"},
      {"many scored V folds",
       [](v1::ExperimentConfig* c) { c->mutable_hyper()->set_value_cv_scored_folds(101); },
       "hyper.value_cv_scored_folds is 101; expected 0..100"},
  };
  for (const BadCase& bad : cases) {
    SCOPED_TRACE(bad.what);
    v1::ExperimentConfig c = Minimal();
    bad.mutate(&c);
    const absl::Status s = ValidateExperimentConfig(c);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(s.message()), HasSubstr(bad.expected));
  }
}

TEST(ExperimentConfigTest, TextParseErrorsNameFileAndLine) {
  absl::StatusOr<v1::ExperimentConfig> c =
      ParseExperimentConfigText("name: \"x\"\nobservation { dimm: 3 }\n", "bad.textproto");
  ASSERT_FALSE(c.ok());
  EXPECT_THAT(std::string(c.status().message()), HasSubstr("bad.textproto:2:"));
  EXPECT_THAT(std::string(c.status().message()), HasSubstr("dimm"));
}

TEST(ExperimentConfigTest, MissingFileIsNotFound) {
  EXPECT_EQ(LoadExperimentConfigFile("/nonexistent/x.textproto").status().code(),
            absl::StatusCode::kNotFound);
  // A directory opens but reads nothing (before: parsed as an empty config, "name ''").
  const absl::Status dir = LoadExperimentConfigFile(REPS_SOURCE_DIR).status();
  EXPECT_EQ(dir.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(dir.message()), HasSubstr("is a directory, not a .textproto file"));
}

TEST(ExperimentConfigTest, BandwidthGroupsFromEitherForm) {
  v1::ExperimentConfig c = Minimal();
  c.mutable_observation()->set_dim(3);
  c.mutable_observation()->add_group_sizes(2);
  c.mutable_observation()->add_group_sizes(1);
  EXPECT_EQ(BandwidthGroups(c), (std::vector<int>{0, 0, 1}));
  c.mutable_observation()->clear_group_sizes();
  for (int g : {1, 0, 1}) c.mutable_observation()->add_bandwidth_group(g);
  EXPECT_TRUE(ValidateExperimentConfig(c).ok());
  EXPECT_EQ(BandwidthGroups(c), (std::vector<int>{1, 0, 1}));
  EXPECT_EQ(NumBandwidthGroups(c), 2);
  c.mutable_observation()->add_group_sizes(3);
  EXPECT_THAT(std::string(ValidateExperimentConfig(c).message()), HasSubstr("not both"));
}

}  // namespace
}  // namespace reps
