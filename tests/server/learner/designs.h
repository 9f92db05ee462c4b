// Bellman-error design matrices built the two ways the learner builds them (random Fourier
// features and exact kernels) on small synthetic pendulum data, for the dual tests.
#ifndef REPS_TESTS_SERVER_LEARNER_DESIGNS_H_
#define REPS_TESTS_SERVER_LEARNER_DESIGNS_H_

#include <vector>

#include "client/runtime/feature_map.h"
#include "gtest/gtest.h"
#include "server/learner/embedding.h"
#include "server/learner/kernels.h"
#include "tests/server/learner/test_data.h"

namespace reps::testing {

struct DesignCase {
  Eigen::VectorXd rewards;
  Eigen::MatrixXd design;
};

struct Flattened {
  Eigen::MatrixXd s, a, next, initial, all_states;
  Eigen::VectorXd r;
};

inline Flattened Flatten(const std::vector<Rollout>& rollouts) {
  const int n = CountTransitions(rollouts);
  int m = 0;
  for (const Rollout& ro : rollouts) m += ro.steps() + 1;
  Flattened f;
  f.s.resize(n, 2);
  f.a.resize(n, 1);
  f.next.resize(n, 2);
  f.r.resize(n);
  f.initial.resize(rollouts.size(), 2);
  f.all_states.resize(m, 2);
  int i = 0, j = 0;
  for (std::size_t k = 0; k < rollouts.size(); ++k) {
    const Rollout& ro = rollouts[k];
    f.initial.row(k) = ro.observations.row(0);
    for (int t = 0; t < ro.steps(); ++t, ++i) {
      f.s.row(i) = ro.observations.row(t);
      f.next.row(i) = ro.observations.row(t + 1);
      f.a.row(i) = ro.actions.row(t);
      f.r(i) = ro.rewards(t);
    }
    for (int t = 0; t <= ro.steps(); ++t) f.all_states.row(j++) = ro.observations.row(t);
  }
  return f;
}

inline DesignCase FeatureDesignCase(uint64_t seed, double gamma = 0.9) {
  const Flattened f = Flatten(PendulumRollouts(25, seed, gamma, 25));
  auto zmap = FeatureMap::Create({{true, false}, {0.9, 2.0}, 40, seed + 1});
  auto psimap = FeatureMap::Create({{true, false, false}, {0.9, 2.0, 1.5}, 60, seed + 2});
  EXPECT_TRUE(zmap.ok() && psimap.ok());
  Eigen::MatrixXd sa(f.s.rows(), 3);
  sa << f.s, f.a;
  const Eigen::MatrixXd psi = psimap->FeaturesBatch(sa);
  auto emb = FeatureEmbedding::Fit(psi, 1e-2);
  EXPECT_TRUE(emb.ok());
  const Eigen::MatrixXd y = zmap->FeaturesBatch(f.s);
  const Eigen::MatrixXd y_next = zmap->FeaturesBatch(f.next);
  const Eigen::VectorXd mu = zmap->FeaturesBatch(f.initial).colwise().mean().transpose();
  return {f.r, BellmanDesign(y, emb->Predict(psi, y_next), mu, gamma)};
}

inline DesignCase KernelDesignCase(uint64_t seed, double gamma = 0.9) {
  const Flattened f = Flatten(PendulumRollouts(60, seed, gamma, 20));
  // Enough samples (about 580 for seed 14) for the numerical rank of the exact kernel design
  // (about 70) to stay well below n, so the feature constraints can be met within a moderate KL
  // bound (small windows of short roll-outs often cannot: see the fallback test).
  const KernelSpec ks{{true, false}, {1.0, 2.5}, 1.0};
  const KernelSpec ka{{false}, {1.5}, 1.0};
  const Eigen::MatrixXd k_sa = GaussianGram(ks, f.s, f.s).cwiseProduct(GaussianGram(ka, f.a, f.a));
  auto emb = KernelEmbedding::Fit(k_sa, 1e-1);
  EXPECT_TRUE(emb.ok());
  const Eigen::MatrixXd y = GaussianGram(ks, f.s, f.all_states);
  const Eigen::MatrixXd y_next = GaussianGram(ks, f.next, f.all_states);
  const Eigen::VectorXd mu = GaussianGram(ks, f.initial, f.all_states).colwise().mean().transpose();
  return {f.r, BellmanDesign(y, emb->Predict(k_sa, y_next), mu, gamma)};
}

}  // namespace reps::testing

#endif  // REPS_TESTS_SERVER_LEARNER_DESIGNS_H_
