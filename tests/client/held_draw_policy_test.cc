#include "client/runtime/held_draw_policy.h"

#include <algorithm>
#include <cmath>
#include <memory>

#include "client/runtime/gaussian_policy.h"
#include "client/runtime/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/client/linear_test_policy.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

using LinearPolicy = testing::LinearTestPolicy;  // mean (s0, -s0), variance 4 + s0^2

TEST(HeldDrawPolicyTest, DrawsTheInnerPolicyEveryHoldCallsAndRepeatsInBetween) {
  auto inner = std::make_shared<const LinearPolicy>();
  auto held = HeldDrawPolicy::Create(inner, 3, 77);
  ASSERT_TRUE(held.ok()) << held.status();
  EXPECT_EQ((*held)->hold(), 3);
  EXPECT_EQ((*held)->state_dim(), 1);
  EXPECT_EQ((*held)->action_dim(), 2);
  // The slow reference: at calls 0, 3, 6, ... the inner mean at that call's state plus its sd
  // times the next two standard normals of Rng(77); the same value until the next draw.
  Rng reference(77);
  double expected0 = 0.0, expected1 = 0.0;
  for (int call = 0; call < 12; ++call) {
    const double s0 = 0.5 * call - 1.0;
    if (call % 3 == 0) {
      const double sd = std::sqrt(4.0 + s0 * s0);
      const double z0 = reference.Normal(), z1 = reference.Normal();
      expected0 = s0 + sd * z0;
      expected1 = -s0 + sd * z1;
    }
    Eigen::VectorXd mean;
    double variance = -1.0;
    (*held)->Evaluate(Eigen::VectorXd::Constant(1, s0), &mean, &variance);
    EXPECT_EQ(variance, 0.0);
    ASSERT_EQ(mean.size(), 2);
    EXPECT_DOUBLE_EQ(mean(0), expected0) << "call " << call;
    EXPECT_DOUBLE_EQ(mean(1), expected1) << "call " << call;
  }
}

TEST(HeldDrawPolicyTest, SampleAppliesTheHeldDrawClippedAndRecordsItRaw) {
  auto bounds = ActionBounds{Eigen::VectorXd::Constant(1, -1.0), Eigen::VectorXd::Constant(1, 1.0)};
  auto white = GaussianPolicy::Exploratory(2, bounds, 5.0);  // mostly beyond the bounds
  ASSERT_TRUE(white.ok());
  auto held = HeldDrawPolicy::Create(std::make_shared<const GaussianPolicy>(*std::move(white)),
                                     4, 5);
  ASSERT_TRUE(held.ok());
  Rng unused(1);  // Sample's own generator: variance 0, so it moves nothing
  int clipped = 0, changes = 0;
  double previous = NAN;
  for (int t = 0; t < 40; ++t) {
    const ActionSample a = (*held)->Sample(Eigen::Vector2d(0.1 * t, 0.0), unused);
    EXPECT_EQ(a.raw(0), a.mean(0));
    EXPECT_DOUBLE_EQ(a.action(0), std::clamp(a.raw(0), -1.0, 1.0));
    EXPECT_EQ(a.clipped, std::abs(a.raw(0)) > 1.0);
    clipped += a.clipped;
    if (t > 0 && a.raw(0) != previous) ++changes;
    if (t % 4 != 0 && t > 0) {
      EXPECT_EQ(a.raw(0), previous) << t;
    }
    previous = a.raw(0);
  }
  EXPECT_EQ(changes, 9);   // a new draw at t = 4, 8, ..., 36 (equal draws have probability 0)
  EXPECT_GT(clipped, 20);  // sd 5 against +-1: most draws clip
}

TEST(HeldDrawPolicyTest, RefusesANullPolicyAndAHoldBelowOne) {
  EXPECT_THAT(std::string(HeldDrawPolicy::Create(nullptr, 2, 1).status().message()),
              HasSubstr("inner policy is null"));
  auto st = HeldDrawPolicy::Create(std::make_shared<const LinearPolicy>(), 0, 1).status();
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(st.message()), HasSubstr("hold must be >= 1 step, got 0"));
}

}  // namespace
}  // namespace reps
