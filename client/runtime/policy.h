// The policy interface a roll-out worker executes: a Gaussian over actions given a state,
// N(mean(s), variance(s) I), with the action clipped to the experiment's bounds on sampling.
// Implementations: GaussianPolicy (random-Fourier-feature Bayesian linear regression, Eq. 15,
// the one workers receive) and the learner's exact-kernel GP policy (Eq. 16-17).
// Implementations are immutable after construction; Evaluate/Sample are thread-safe given
// one Rng per thread. The one exception is HeldDrawPolicy (held_draw_policy.h), whose draws
// follow its own calls: one roll-out at a time, one thread.
#ifndef REPS_CLIENT_RUNTIME_POLICY_H_
#define REPS_CLIENT_RUNTIME_POLICY_H_

#include <memory>
#include <utility>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "client/runtime/rng.h"

namespace reps {

struct ActionBounds {
  Eigen::VectorXd low;   // per action dim
  Eigen::VectorXd high;  // per action dim, high > low
  int dim() const { return static_cast<int>(low.size()); }
  // True if every dim is finite with low < high.
  absl::Status Validate(const char* field) const;
};

struct ActionSample {
  Eigen::VectorXd mean;    // policy mean at the state (unclipped)
  double stddev = 0.0;     // policy standard deviation at the state (every action dim)
  Eigen::VectorXd raw;     // the Gaussian draw before clipping
  Eigen::VectorXd action;  // the draw clipped to the bounds: what is applied and recorded
  bool clipped = false;    // whether any dim was clipped
};

class Policy {
 public:
  virtual ~Policy() = default;
  virtual int state_dim() const = 0;
  virtual int action_dim() const = 0;
  virtual const ActionBounds& bounds() const = 0;
  // Mean (action_dim()) and variance (shared by all action dims) at state s.
  virtual void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                        double* variance) const = 0;

  // Evaluate at every row of `states` (n x state_dim): means n x action_dim, variances n.
  // The default calls Evaluate row by row; GaussianPolicy and the learner's kernel policy use
  // matrix products (the same values up to rounding). Not for stateful policies
  // (HeldDrawPolicy draws in Evaluate).
  virtual void EvaluateBatch(const Eigen::Ref<const Eigen::MatrixXd>& states,
                             Eigen::MatrixXd* means, Eigen::VectorXd* variances) const;

  // Draws one action: mean + sqrt(variance) * N(0, 1) per dim (dims in order), then clips.
  ActionSample Sample(const Eigen::Ref<const Eigen::VectorXd>& s, Rng& rng) const;
  // The mean action clipped to the bounds (for deterministic evaluation).
  Eigen::VectorXd MeanAction(const Eigen::Ref<const Eigen::VectorXd>& s) const;
};

// Another policy's mean with a fixed variance in place of its own, the same at every state
// (reps-experiment --eval_mean_noise_std: what a learned mean scores with a given noise).
class FixedVariancePolicy : public Policy {
 public:
  FixedVariancePolicy(std::shared_ptr<const Policy> inner, double variance)
      : inner_(std::move(inner)), variance_(variance) {}
  int state_dim() const override { return inner_->state_dim(); }
  int action_dim() const override { return inner_->action_dim(); }
  const ActionBounds& bounds() const override { return inner_->bounds(); }
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override {
    inner_->Evaluate(s, mean, variance);
    *variance = variance_;
  }

 private:
  std::shared_ptr<const Policy> inner_;
  double variance_;
};

// Another policy's mean with variance 0: its Sample is the clipped mean (what the robot
// bridge's --evaluate and reps-experiment --eval_mean run).
class MeanPolicy : public FixedVariancePolicy {
 public:
  explicit MeanPolicy(std::shared_ptr<const Policy> inner)
      : FixedVariancePolicy(std::move(inner), 0.0) {}
};

}  // namespace reps

#endif  // REPS_CLIENT_RUNTIME_POLICY_H_
