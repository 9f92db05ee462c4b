// Diagnostic harness (not part of the build): the C++ learner's update on a window written by
// one_update_compare.py, with the NumPy reference's hand-set hyper-parameters. Prints eta, KL,
// ESS, g and the dual's dimension, writes the weights and Bellman errors to argv[4], and
// prints the policy mean and sd at the same 15 states. Built against a Release build/:
//   ABSL=$(ls /usr/lib/x86_64-linux-gnu/libabsl_*.so | sed 's|.*/lib\(absl_[a-z0-9_]*\)\.so|-l\1|')
//   g++ -O3 -DNDEBUG -march=native -std=c++17 -I. -Ibuild -I/usr/include/eigen3 \
//     results/reference/one_update_harness.cc -o /tmp/harness/h build/sim/libreps_experiment.a \
//     build/sim/libreps_sim.a build/server/libreps_learner.a build/client/libreps_plot.a \
//     build/client/libreps_runtime.a $(pkg-config --libs opencv4) \
//     -Wl,--start-group $ABSL -Wl,--end-group -lpthread
// Usage: h WINDOW_FILE LEARNER_SEED VALUE_BASIS_RATIO WEIGHTS_OUT
#include <cstdio>
#include <fstream>
#include <iostream>
#include "server/learner/learner.h"
#include "sim/environments.h"
#include "sim/experiment.h"
using namespace reps;
int main(int argc, char** argv) {
  std::ifstream in(argv[1]);
  int n; in >> n;
  std::vector<Rollout> w;
  for (int k = 0; k < n; ++k) {
    int T; in >> T;
    Rollout r;
    r.observations.resize(T + 1, 2); r.actions.resize(T, 1); r.raw_actions.resize(T, 1); r.rewards.resize(T);
    for (int t = 0; t <= T; ++t) in >> r.observations(t, 0) >> r.observations(t, 1);
    for (int t = 0; t < T; ++t) in >> r.actions(t, 0) >> r.raw_actions(t, 0) >> r.rewards(t);
    r.clipped.assign(T, 0);
    w.push_back(r);
  }
  auto eo = DefaultExperimentOptions("pendulum", "uniform");
  LearnerOptions o = eo->learner;
  o.seed = std::atoi(argv[2]);
  o.hyper.value_bandwidths = {0.5, 3}; o.optimize_value_bandwidths = false;
  o.hyper.action_bandwidths = {10}; o.hyper.embedding_regularizer = 0.01; o.optimize_embedding = false;
  o.hyper.policy_bandwidths = {0.5, 3}; o.hyper.policy_noise_variance = 100; o.hyper.policy_prior_variance = 900;
  o.optimize_policy = false; o.optimize_policy_bandwidths = false;
  o.value_basis_ratio = std::atof(argv[3]);
  auto learner = Learner::Create(o);
  if (!learner.ok()) { std::cerr << learner.status() << "\n"; return 1; }
  auto u = learner->Update(w);
  if (!u.ok()) { std::cerr << u.status() << "\n"; return 1; }
  const auto& d = u->diagnostics.dual;
  std::printf("eta %.4f kl %.4f ess %.1f g %.4f dim %d\n", d.eta, d.kl, d.ess, d.value, u->diagnostics.dual_dimension);
  std::FILE* f = std::fopen(argv[4], "w");
  for (int i = 0; i < u->weights.size(); ++i) std::fprintf(f, "%.10g %.10g\n", u->weights(i), d.delta(i));
  std::fclose(f);
  for (double th : {-1.0, 0.0, 1.0, 2.0, 3.14}) for (double v : {-4.0, 0.0, 4.0}) {
    Eigen::VectorXd s(2); s << th, v; Eigen::VectorXd m; double var;
    u->policy->Evaluate(s, &m, &var);
    std::printf("s %5.2f %5.2f mean %8.3f sd %6.3f\n", th, v, m(0), std::sqrt(var));
  }
}
