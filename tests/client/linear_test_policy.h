// A fake Policy for tests: one state dim, two action dims in [-3, 3], mean (s0, -s0) and
// variance 4 + s0^2, so that a wrapper's or an estimator's result can be computed by hand.
#ifndef REPS_TESTS_CLIENT_LINEAR_TEST_POLICY_H_
#define REPS_TESTS_CLIENT_LINEAR_TEST_POLICY_H_

#include "Eigen/Core"
#include "client/runtime/policy.h"

namespace reps::testing {

class LinearTestPolicy : public Policy {
 public:
  int state_dim() const override { return 1; }
  int action_dim() const override { return 2; }
  const ActionBounds& bounds() const override { return bounds_; }
  void Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                double* variance) const override {
    mean->resize(2);
    (*mean)(0) = s(0);
    (*mean)(1) = -s(0);
    *variance = 4.0 + s(0) * s(0);
  }

 private:
  ActionBounds bounds_{Eigen::VectorXd::Constant(2, -3.0), Eigen::VectorXd::Constant(2, 3.0)};
};

}  // namespace reps::testing

#endif  // REPS_TESTS_CLIENT_LINEAR_TEST_POLICY_H_
