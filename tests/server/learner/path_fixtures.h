// The small problem the path tests share (paths_test.cc, sparse_policy_test.cc): the
// pendulum-like layout of test_data.h (a periodic angle and a velocity, one action in [-5, 5]),
// its roll-outs flattened, fixed hyper-parameters and log-normal weights.
#ifndef REPS_TESTS_SERVER_LEARNER_PATH_FIXTURES_H_
#define REPS_TESTS_SERVER_LEARNER_PATH_FIXTURES_H_

#include <cmath>
#include <cstdint>
#include <utility>

#include "Eigen/Core"
#include "gtest/gtest.h"
#include "server/learner/paths.h"
#include "server/learner/window.h"
#include "tests/server/learner/test_data.h"

namespace reps::testing {

inline PathSettings SmallPathSettings(int num_features) {
  PathSettings s;
  s.periodic = {true, false};
  s.groups = {0, 1};
  s.bounds = {Eigen::VectorXd::Constant(1, -5), Eigen::VectorXd::Constant(1, 5)};
  s.gamma = 0.9;
  s.num_features_value = s.num_features_embedding = s.num_features_policy = num_features;
  return s;
}

inline HyperParameters SmallPathHyper() {
  HyperParameters h;
  h.value_bandwidths = {0.8, 2.0};
  h.action_bandwidths = {1.5};
  h.embedding_regularizer = 0.05;
  h.policy_bandwidths = {0.7, 1.8};
  h.policy_prior_variance = 3.0;
  h.policy_noise_variance = 0.4;
  return h;
}

inline TransitionData SmallPathData(int rollouts, uint64_t seed) {
  auto d = FlattenWindow(PendulumRollouts(rollouts, seed, 0.85, 15), 2, 1);
  EXPECT_TRUE(d.ok());
  return *std::move(d);
}

// exp(N(0, 1)) per transition, scaled to mean 1.
inline Eigen::VectorXd LogNormalWeights(int n, uint64_t seed) {
  Rng rng(seed);
  Eigen::VectorXd w(n);
  for (int i = 0; i < n; ++i) w(i) = std::exp(rng.Normal());
  return w / w.mean();
}

}  // namespace reps::testing

#endif  // REPS_TESTS_SERVER_LEARNER_PATH_FIXTURES_H_
