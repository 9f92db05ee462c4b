// The sparse GP policies' path (paths.h, MakeSparsePolicyPath): the feature path for the dual
// and the embedding, a SparseGpPolicy for the policy.
#include <limits>
#include <utility>
#include <vector>

#include "client/runtime/status_macros.h"
#include "server/learner/paths.h"
#include "server/learner/policy_fit.h"
#include "server/learner/sparse_policy.h"

namespace reps {
namespace {

class SparsePolicyPath : public LearnerPath {
 public:
  SparsePolicyPath(PathSettings s, SparsePolicyKind kind)
      : LearnerPath(s), kind_(kind), inner_(MakeFeaturePath(std::move(s))) {}

  absl::StatusOr<Design> BuildDesign(const TransitionData& data,
                                     const HyperParameters& h) const override {
    return inner_->BuildDesign(data, h);
  }
  double EmbeddingCvError(const TransitionData& data, const HyperParameters& h,
                          CvCache* cache) const override {
    return inner_->EmbeddingCvError(data, h, cache);
  }
  // The feature path's cache (EmbeddingCvError's); the policy CV keeps none.
  std::unique_ptr<CvCache> NewCache() const override { return inner_->NewCache(); }

  absl::StatusOr<FittedPolicy> FitPolicy(const TransitionData& data,
                                         const Eigen::VectorXd& weights,
                                         const HyperParameters& h) const override {
    ASSIGN_OR_RETURN(SparseGpPolicy policy,
                     SparseGpPolicy::Fit(kind_, Kernel(h), settings_.policy_inducing, data.states,
                                         data.policy_actions, weights, h.policy_noise_variance,
                                         settings_.bounds, h.policy_ridge_factor));
    FittedPolicy out;
    out.policy = std::make_shared<SparseGpPolicy>(std::move(policy));
    return out;
  }

  double PolicyCvLoss(const TransitionData& data, const Eigen::VectorXd& weights,
                      const HyperParameters& h, CvCache* /*cache*/) const override {
    const Eigen::VectorXd w = NormalizePolicyWeights(weights);
    const std::vector<std::vector<int>> folds = PolicyFolds(data, kSparsePolicyCvFolds);
    std::vector<int> fold_of(data.size());
    for (std::size_t f = 0; f < folds.size(); ++f) {
      for (int i : folds[f]) fold_of[i] = static_cast<int>(f);
    }
    double loss = 0.0;
    for (std::size_t f = 0; f < folds.size(); ++f) {
      const std::vector<int>& test = folds[f];
      std::vector<int> train;
      for (int i = 0; i < data.size(); ++i) {
        if (fold_of[i] != static_cast<int>(f)) train.push_back(i);
      }
      if (train.empty() || test.empty()) return std::numeric_limits<double>::infinity();
      // The window's normalisation, not the fold's (as the other paths' downdates).
      absl::StatusOr<SparseGpPolicy> policy = SparseGpPolicy::FitWithNoiseWeights(
          kind_, Kernel(h), settings_.policy_inducing, TransitionData::Rows(data.states, train),
          TransitionData::Rows(data.policy_actions, train), TransitionData::Rows(w, train),
          h.policy_noise_variance, settings_.bounds, h.policy_ridge_factor);
      if (!policy.ok()) return std::numeric_limits<double>::infinity();
      Eigen::MatrixXd mean;
      Eigen::VectorXd var;
      policy->EvaluateBatch(TransitionData::Rows(data.states, test), &mean, &var);
      const Eigen::MatrixXd af = TransitionData::Rows(data.policy_actions, test);
      const Eigen::VectorXd wf = TransitionData::Rows(w, test);
      loss += HeldOutPolicyLoss(data, test, af, mean, var, wf, h.policy_noise_variance);
    }
    return loss / w.sum();
  }

 private:
  KernelSpec Kernel(const HyperParameters& h) const {
    return {settings_.periodic, ExpandGroups(h.policy_bandwidths, settings_.groups),
            h.policy_prior_variance};
  }

  SparsePolicyKind kind_;
  std::unique_ptr<LearnerPath> inner_;
};

}  // namespace

std::unique_ptr<LearnerPath> MakeSparsePolicyPath(PathSettings settings, SparsePolicyKind kind) {
  return std::make_unique<SparsePolicyPath>(std::move(settings), kind);
}

}  // namespace reps
