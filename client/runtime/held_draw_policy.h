// Held draws: a stateful wrapper that samples another policy once every `hold` calls and
// repeats that draw in between (piecewise-constant exploration noise). White noise at a fast
// control rate averages out within a swing; a push held for a quarter of one pumps energy
// (the pendulum from hanging, README). It is the one stateful Policy: Evaluate draws (at its
// 1st, (hold+1)th, ... call) and returns the held draw as the mean with variance 0, so that
// Policy::Sample applies it clipped and records it as the raw draw. Use one object per
// roll-out (or run of roll-outs) on one thread; the roll-out loop calls Evaluate once a step.
#ifndef REPS_CLIENT_RUNTIME_HELD_DRAW_POLICY_H_
#define REPS_CLIENT_RUNTIME_HELD_DRAW_POLICY_H_

#include <cstdint>
#include <memory>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "client/runtime/policy.h"
#include "client/runtime/rng.h"

namespace reps {

class HeldDrawPolicy : public Policy {
 public:
  // InvalidArgument for a null `inner` or `hold` < 1. `seed` seeds the draws.
  static absl::StatusOr<std::unique_ptr<HeldDrawPolicy>> Create(
      std::shared_ptr<const Policy> inner, int hold, uint64_t seed);

  int state_dim() const override { return inner_->state_dim(); }
  int action_dim() const override { return inner_->action_dim(); }
  const ActionBounds& bounds() const override { return inner_->bounds(); }
  // At every hold-th call (the first included): draws inner mean(s) + sd(s) N(0, 1) per dim
  // (unclipped) and holds it. Returns the held draw, variance 0.
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override;

  int hold() const { return hold_; }
  // The wrapped policy (whose mean, not the held draws, is this policy's mean policy).
  const std::shared_ptr<const Policy>& inner() const { return inner_; }

 private:
  HeldDrawPolicy(std::shared_ptr<const Policy> inner, int hold, uint64_t seed)
      : inner_(std::move(inner)), hold_(hold), rng_(seed) {}

  std::shared_ptr<const Policy> inner_;
  int hold_;
  mutable Rng rng_;
  mutable Eigen::VectorXd held_;
  mutable int64_t calls_ = 0;
};

}  // namespace reps

#endif  // REPS_CLIENT_RUNTIME_HELD_DRAW_POLICY_H_
