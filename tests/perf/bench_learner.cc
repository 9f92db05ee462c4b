// Benchmarks of one NP-REPS iteration and of policy evaluation (issue 2). Data: roll-outs of
// the paper's pendulum (sim/pendulum, Sec. 3.5) under a zero-mean Gaussian policy of std 10 Nm
// with reset probability 0.02, as many roll-outs as needed for the requested number of
// transitions (at least 30). Names are fixed so results compare across changes:
//   BM_Update/<n>/<L>                     fixed hyper-parameters, L features for V, psi, policy
//   BM_UpdateWithHyperparameters/<n>/<L>  the same with the Sec. 2.6 searches on, as in every
//                                         iteration after the first: the searches start from
//                                         the previous update's choice (an update on another
//                                         window of the same policy, done before timing)
//   BM_UpdateWithHyperparametersCold/<n>/<L>  the first iteration: searches from the defaults
//   BM_UpdateOnSearchBasis/<n>/<L>        BM_Update with the update's dual on V's search basis
//                                         (LearnerOptions::update_value_basis_ratio = 0, the
//                                         default before 2026-12-17): what the fine basis costs
//   BM_UpdateWithValueCvFolds/<n>/<L>/<K>/<m>
//                                         BM_UpdateWithHyperparameters with K folds for V's
//                                         TD-error CV (LearnerOptions::value_cv_folds; the
//                                         default is 2), m of them scored (0: all;
//                                         value_cv_scored_folds): what more folds cost
//   BM_PolicySample/<input dims>/<L>      one action (mean, variance, sample)
//   BM_ReferenceGram/<n>/<L>              an n x L feature Gram (Phi^T Phi): the machine's
//                                         speed at the learner's dominant primitive, as a
//                                         baseline to quote the others against
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>
#include <memory>
#include <utility>
#include <vector>

#include "benchmark/benchmark.h"
#include "client/runtime/gaussian_policy.h"
#include "server/learner/learner.h"
#include "server/learner/linalg.h"
#include "server/learner/malloc_tuning.h"
#include "sim/environments.h"
#include "sim/rollout_loop.h"

namespace reps {
namespace {

const std::vector<Rollout>& PendulumWindow(int min_transitions, uint64_t seed = 2024) {
  static auto* cache = new std::map<std::pair<int, uint64_t>, std::vector<Rollout>>();
  auto it = cache->find({min_transitions, seed});
  if (it != cache->end()) return it->second;
  auto env = MakeEnvironment("pendulum");
  auto policy = GaussianPolicy::Exploratory(2, (*env)->action_bounds(), 10.0);
  Rng rng(seed);
  std::vector<Rollout> window;
  int n = 0;
  while (window.size() < 30 || n < min_transitions) {
    auto r = RunRollout(**env, *policy, rng);
    n += r->steps();
    window.push_back(*std::move(r));
  }
  return cache->emplace(std::make_pair(min_transitions, seed), std::move(window)).first->second;
}

LearnerOptions PendulumOptions(int num_features, bool search) {
  LearnerOptions o;
  o.state_dim = 2;
  o.periodic = {true, false};
  o.action_bounds = {Eigen::VectorXd::Constant(1, -30.0), Eigen::VectorXd::Constant(1, 30.0)};
  o.gamma = 0.98;
  o.epsilon = 0.5;
  o.num_features_value = o.num_features_embedding = o.num_features_policy = num_features;
  o.optimize_embedding = o.optimize_value_bandwidths = o.optimize_policy = search;
  o.hyper.value_bandwidths = {0.5, 3.0};
  o.hyper.policy_bandwidths = {0.5, 3.0};
  o.hyper.action_bandwidths = {10.0};
  o.hyper.embedding_regularizer = 0.1;
  o.hyper.policy_prior_variance = 400.0;
  o.hyper.policy_noise_variance = 100.0;
  return o;
}

// adjust, when given, changes the options away from their defaults before the learner is made.
void RunUpdates(benchmark::State& state, bool search, bool warm = false,
                const std::function<void(LearnerOptions&)>& adjust = nullptr) {
  const std::vector<Rollout>& window = PendulumWindow(static_cast<int>(state.range(0)));
  LearnerOptions options = PendulumOptions(static_cast<int>(state.range(1)), search);
  if (adjust) adjust(options);
  int transitions = 0, dual_dim = 0, dual_rounds = 0, dual_newton = 0;
  double dual_seconds = 0, hyper_seconds = 0, design_seconds = 0, policy_seconds = 0;
  bool feasible = true;
  // One untimed update first: the process heap is then as a running daemon's is after its
  // first update (main() applies reps-server's malloc settings, which keep freed memory for
  // reuse). Without it, a benchmark of one iteration (n = 20000) would time the one-off cost
  // of faulting in every page of the update's matrices.
  if (auto warm_up = Learner::Create(options); warm_up.ok()) (void)warm_up->Update(window);
  for (auto _ : state) {
    // A fresh learner each time: no warm start from a previous identical update. The warm
    // variant first updates on another window (untimed), as the previous iteration would.
    state.PauseTiming();
    auto learner = Learner::Create(options);
    if (warm) (void)learner->Update(PendulumWindow(static_cast<int>(state.range(0)), 77));
    state.ResumeTiming();
    auto result = learner->Update(window);
    if (!result.ok()) {
      state.SkipWithError(std::string(result.status().message()).c_str());
      return;
    }
    benchmark::DoNotOptimize(result->policy);
    transitions = result->diagnostics.num_transitions;
    dual_dim = result->diagnostics.dual.reduced_dimension;
    dual_rounds = result->diagnostics.dual.iterations;
    dual_newton = result->diagnostics.dual.newton_steps;
    dual_seconds = result->diagnostics.seconds.dual;
    design_seconds = result->diagnostics.seconds.embedding;
    policy_seconds = result->diagnostics.seconds.policy;
    hyper_seconds = result->diagnostics.seconds.hyperparameters;
    feasible = feasible && result->diagnostics.dual.feasible;
  }
  state.counters["n"] = transitions;
  state.counters["dual_dim"] = dual_dim;
  state.counters["dual_s"] = dual_seconds;
  state.counters["design_s"] = design_seconds;  // V basis, embedding and Bellman design
  state.counters["policy_s"] = policy_seconds;  // the final policy fit
  state.counters["dual_rounds"] = dual_rounds;
  state.counters["dual_newton"] = dual_newton;
  state.counters["search_s"] = hyper_seconds;
  state.counters["feasible"] = feasible;
}

void BM_Update(benchmark::State& state) { RunUpdates(state, false); }
BENCHMARK(BM_Update)
    ->Args({1500, 500})
    ->Args({1500, 100})
    ->Args({1500, 1000})
    ->Args({5000, 500})
    ->Args({20000, 500})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_UpdateOnSearchBasis(benchmark::State& state) {
  RunUpdates(state, false, false, [](LearnerOptions& o) { o.update_value_basis_ratio = 0.0; });
}
BENCHMARK(BM_UpdateOnSearchBasis)->Args({1500, 500})->Args({20000, 500})
    ->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_UpdateWithHyperparameters(benchmark::State& state) { RunUpdates(state, true, true); }
BENCHMARK(BM_UpdateWithHyperparameters)->Args({1500, 500})->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_UpdateWithHyperparametersCold(benchmark::State& state) { RunUpdates(state, true); }
BENCHMARK(BM_UpdateWithHyperparametersCold)->Args({1500, 500})->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// One searched, warm update per method on the same window (args: n, L, method as
// LearnerMethod's value, the policy's L): rff (the baseline), rff-exact-dual with 500 and with
// 1500 policy features (deploy/experiments/pendulum-exact-dual.textproto), exact; then Fig. 5d's
// approximations at 500 features or inducing inputs: sub-sampling, nystrom-dual, and the three
// sparse GP policies (spgp, plv, sparse-gp).
void BM_UpdateByMethod(benchmark::State& state) {
  const auto method = static_cast<LearnerMethod>(state.range(2));
  const int policy_features = static_cast<int>(state.range(3));
  state.SetLabel(LearnerMethodName(method));
  RunUpdates(state, true, true, [method, policy_features](LearnerOptions& o) {
    o.method = method;
    o.num_features_policy = policy_features;
  });
}
BENCHMARK(BM_UpdateByMethod)
    ->Args({1500, 500, static_cast<int>(LearnerMethod::kFeatures), 500})
    ->Args({1500, 500, static_cast<int>(LearnerMethod::kFeaturesExactDual), 500})
    ->Args({1500, 500, static_cast<int>(LearnerMethod::kFeaturesExactDual), 1500})
    ->Args({1500, 500, static_cast<int>(LearnerMethod::kExact), 500})
    ->Args({1500, 500, static_cast<int>(LearnerMethod::kSubsample), 500})
    ->Args({1500, 500, static_cast<int>(LearnerMethod::kNystromDual), 500})
    ->Args({1500, 500, static_cast<int>(LearnerMethod::kSpgp), 500})
    ->Args({1500, 500, static_cast<int>(LearnerMethod::kPlv), 500})
    ->Args({1500, 500, static_cast<int>(LearnerMethod::kSparseRegression), 500})
    ->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_UpdateWithValueCvFolds(benchmark::State& state) {
  const int folds = static_cast<int>(state.range(2));
  const int scored = static_cast<int>(state.range(3));
  RunUpdates(state, true, true, [folds, scored](LearnerOptions& o) {
    o.value_cv_folds = folds;
    o.value_cv_scored_folds = scored;
  });
}
BENCHMARK(BM_UpdateWithValueCvFolds)->Args({1500, 500, 2, 0})->Args({1500, 500, 10, 0})
    ->Args({1500, 500, 10, 3})
    ->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_PolicySample(benchmark::State& state) {
  // A policy with random weights and a random dense Cholesky factor; input dims are
  // non-periodic except for the pendulum's case of 3 transformed dims ([cos, sin](theta), thetadot).
  const int dims = static_cast<int>(state.range(0));
  const int num = static_cast<int>(state.range(1));
  std::vector<bool> periodic;
  if (dims == 3) {
    periodic = {true, false};
  } else {
    periodic.assign(dims, false);
  }
  auto map = FeatureMap::Create({periodic, std::vector<double>(periodic.size(), 1.5), num, 5});
  Rng rng(3);
  Eigen::MatrixXd w(num, 1), f = Eigen::MatrixXd::Zero(num, num);
  for (int i = 0; i < num; ++i) {
    w(i, 0) = rng.Normal();
    for (int j = 0; j <= i; ++j) f(i, j) = 0.01 * rng.Normal();
  }
  auto policy = GaussianPolicy::Create(*map, w, f, 0.5,
                                       {Eigen::VectorXd::Constant(1, -30), Eigen::VectorXd::Constant(1, 30)});
  Eigen::VectorXd s(periodic.size());
  for (Eigen::Index d = 0; d < s.size(); ++d) s(d) = rng.Uniform(-1, 1);
  for (auto _ : state) {
    const ActionSample a = policy->Sample(s, rng);
    benchmark::DoNotOptimize(a.action.data());
  }
}
BENCHMARK(BM_PolicySample)->Args({601, 1000})->Args({3, 500})->Unit(benchmark::kMicrosecond);

void BM_ReferenceGram(benchmark::State& state) {
  Rng rng(1);
  Eigen::MatrixXd x(state.range(0), state.range(1));
  for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = rng.Normal();
  for (auto _ : state) {
    Eigen::MatrixXd g = GramOfColumns(x);
    benchmark::DoNotOptimize(g.data());
  }
}
BENCHMARK(BM_ReferenceGram)->Args({1500, 500})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace reps

// The malloc settings of reps-server and reps-experiment (server/learner/malloc_tuning.h), so
// that the figures are those of the programs that run updates. REPS_BENCH_MALLOC_RETAIN_MIB=0
// measures with glibc's defaults instead.
int main(int argc, char** argv) {
  int64_t retain = reps::kDefaultMallocRetainMib;
  if (const char* env = std::getenv("REPS_BENCH_MALLOC_RETAIN_MIB")) retain = std::atoll(env);
  if (absl::Status s = reps::KeepFreedMemoryForReuse(retain); !s.ok()) {
    std::fprintf(stderr, "bench_learner: %s\n", std::string(s.message()).c_str());
    return 2;
  }
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
