// Policies for the sim tests: a state-feedback function with optional Gaussian noise, so tests
// can drive environments with known controllers through the real roll-out loop.
#ifndef REPS_TESTS_SIM_TEST_POLICIES_H_
#define REPS_TESTS_SIM_TEST_POLICIES_H_

#include <functional>
#include <utility>

#include "Eigen/Core"
#include "client/runtime/policy.h"

namespace reps {
namespace testing_sim {

class FunctionPolicy : public Policy {
 public:
  using Fn = std::function<Eigen::VectorXd(const Eigen::VectorXd&)>;
  FunctionPolicy(int state_dim, ActionBounds bounds, Fn fn, double stddev = 0.0)
      : state_dim_(state_dim), bounds_(std::move(bounds)), fn_(std::move(fn)), stddev_(stddev) {}

  int state_dim() const override { return state_dim_; }
  int action_dim() const override { return bounds_.dim(); }
  const ActionBounds& bounds() const override { return bounds_; }
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override {
    *mean = fn_(Eigen::VectorXd(s));
    *variance = stddev_ * stddev_;
  }

 private:
  int state_dim_;
  ActionBounds bounds_;
  Fn fn_;
  double stddev_;
};

// A policy that always asks for `value` in every action dim (with optional noise).
inline FunctionPolicy ConstantPolicy(int state_dim, const ActionBounds& bounds, double value,
                                     double stddev = 0.0) {
  const int dims = bounds.dim();
  return FunctionPolicy(
      state_dim, bounds,
      [dims, value](const Eigen::VectorXd&) { return Eigen::VectorXd::Constant(dims, value); },
      stddev);
}

}  // namespace testing_sim
}  // namespace reps

#endif  // REPS_TESTS_SIM_TEST_POLICIES_H_
