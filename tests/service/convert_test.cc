#include "client/rpc/convert.h"

#include <cmath>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

GaussianPolicy MakePolicy(int num_features) {
  FeatureMapSpec spec{{true, false, false}, {0.7, 1.3, 2.0}, num_features, 42};
  absl::StatusOr<FeatureMap> map = FeatureMap::Create(spec);
  EXPECT_TRUE(map.ok()) << map.status();
  Eigen::MatrixXd w(num_features, 2);
  Eigen::MatrixXd f = Eigen::MatrixXd::Zero(num_features, num_features);
  for (int i = 0; i < num_features; ++i) {
    w(i, 0) = 0.1 * i - 1.0;
    w(i, 1) = std::sin(0.3 * i);
    for (int j = 0; j <= i; ++j) f(i, j) = (i == j) ? 0.5 + 0.01 * i : 0.001 * (i - j);
  }
  ActionBounds b;
  b.low = Eigen::Vector2d(-3, -4);
  b.high = Eigen::Vector2d(3, 5);
  absl::StatusOr<GaussianPolicy> p =
      GaussianPolicy::Create(*std::move(map), w, f, 0.25, b);
  EXPECT_TRUE(p.ok()) << p.status();
  return *std::move(p);
}

// Per dim its group, from each of the three ways a layout gives groups; and the names a plot's
// axis gets from group_names (the deployed pendulum's and robot's layouts).
TEST(ObservationLayoutTest, GroupsAndDimLabels) {
  v1::ObservationLayout pendulum;
  pendulum.set_dim(2);
  pendulum.add_periodic_dims(0);
  pendulum.add_group_names("theta");
  pendulum.add_group_names("theta_dot");
  EXPECT_EQ(BandwidthGroupsOf(pendulum), (std::vector<int>{0, 1}));
  EXPECT_EQ(ObservationDimLabel(pendulum, 0), "theta (observation[0])");
  EXPECT_EQ(ObservationDimLabel(pendulum, 1), "theta_dot (observation[1])");
  EXPECT_EQ(ObservationDimLabel(pendulum, 2), "observation[2]");  // no such dim: as it is

  v1::ObservationLayout robot;
  robot.set_dim(601);
  for (int n : {300, 300, 1}) robot.add_group_sizes(n);
  for (const char* n : {"image", "image_difference", "previous_torque"}) robot.add_group_names(n);
  const std::vector<int> groups = BandwidthGroupsOf(robot);
  ASSERT_EQ(groups.size(), 601u);
  EXPECT_EQ(groups[299], 0);
  EXPECT_EQ(groups[300], 1);
  EXPECT_EQ(groups[600], 2);
  EXPECT_EQ(ObservationDimLabel(robot, 17), "observation[17] (image)");
  EXPECT_EQ(ObservationDimLabel(robot, 600), "previous_torque (observation[600])");

  v1::ObservationLayout tied;  // bandwidth_group, one name left empty
  tied.set_dim(3);
  for (int g : {1, 0, 1}) tied.add_bandwidth_group(g);
  tied.add_group_names("speed");
  tied.add_group_names("");
  EXPECT_EQ(BandwidthGroupsOf(tied), (std::vector<int>{1, 0, 1}));
  EXPECT_EQ(ObservationDimLabel(tied, 1), "speed (observation[1])");
  EXPECT_EQ(ObservationDimLabel(tied, 0), "observation[0]");
  tied.clear_group_names();
  EXPECT_EQ(ObservationDimLabel(tied, 1), "observation[1]");
}

TEST(ConvertTest, PolicyRoundTripIsExact) {
  const GaussianPolicy p = MakePolicy(17);
  v1::Policy msg;
  PolicyToProto(p, {"pendulum", 7, 6, 1234}, /*include_feature_matrices=*/false, &msg);
  EXPECT_EQ(msg.version(), 7);
  EXPECT_EQ(msg.iteration(), 6);
  EXPECT_EQ(msg.experiment(), "pendulum");
  EXPECT_EQ(msg.covariance_factor_size(), 17 * 18 / 2);
  EXPECT_EQ(msg.mean_weights_size(), 34);
  EXPECT_FALSE(msg.has_feature_matrices());
  EXPECT_EQ(msg.feature_map().fingerprint(), p.features().fingerprint());

  std::string wire;
  ASSERT_TRUE(msg.SerializeToString(&wire));
  v1::Policy back_msg;
  ASSERT_TRUE(back_msg.ParseFromString(wire));
  absl::StatusOr<GaussianPolicy> back = PolicyFromProto(back_msg);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->mean_weights(), p.mean_weights());
  EXPECT_EQ(back->covariance_factor(), p.covariance_factor());
  EXPECT_EQ(back->noise_variance(), p.noise_variance());
  EXPECT_EQ(back->features().omega(), p.features().omega());
  EXPECT_EQ(back->bounds().high, p.bounds().high);
  const Eigen::Vector3d s(0.4, -1.0, 2.5);
  EXPECT_EQ(back->Mean(s), p.Mean(s));
  EXPECT_EQ(back->Variance(s), p.Variance(s));
}

TEST(ConvertTest, FeatureMatricesShippedMatchRegenerated) {
  const GaussianPolicy p = MakePolicy(9);
  v1::Policy msg;
  PolicyToProto(p, {"x", 2, 1, 0}, /*include_feature_matrices=*/true, &msg);
  ASSERT_TRUE(msg.has_feature_matrices());
  EXPECT_EQ(msg.feature_matrices().rows(), 9u);
  EXPECT_EQ(msg.feature_matrices().cols(), 4u);  // one periodic dim becomes (cos, sin)
  EXPECT_TRUE(PolicyFromProto(msg).ok());
  msg.mutable_feature_matrices()->set_omega(3, 123.0);
  absl::StatusOr<GaussianPolicy> bad = PolicyFromProto(msg);
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("feature_matrices.omega[0][3]"));
}

TEST(ConvertTest, ExploratoryPolicyRoundTrips) {
  ActionBounds b;
  b.low = Eigen::VectorXd::Constant(1, -30);
  b.high = Eigen::VectorXd::Constant(1, 30);
  absl::StatusOr<GaussianPolicy> p = GaussianPolicy::Exploratory(2, b, 30.0);
  ASSERT_TRUE(p.ok());
  v1::Policy msg;
  PolicyToProto(*p, {"pendulum", 1, 0, 0}, true, &msg);
  EXPECT_TRUE(msg.exploratory());
  EXPECT_EQ(msg.mean_weights_size(), 0);
  absl::StatusOr<GaussianPolicy> back = PolicyFromProto(msg);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(back->is_exploratory());
  EXPECT_EQ(back->Variance(Eigen::Vector2d(1, 2)), 900.0);
}

TEST(ConvertTest, RejectsPolicyWithWrongFingerprintOrShapes) {
  const GaussianPolicy p = MakePolicy(5);
  v1::Policy msg;
  PolicyToProto(p, {"x", 2, 1, 0}, false, &msg);
  {
    v1::Policy m = msg;
    m.mutable_feature_map()->set_fingerprint(m.feature_map().fingerprint() + 1);
    EXPECT_THAT(std::string(PolicyFromProto(m).status().message()),
                HasSubstr("feature_map.fingerprint"));
  }
  {
    v1::Policy m = msg;
    m.add_mean_weights(1.0);
    EXPECT_THAT(std::string(PolicyFromProto(m).status().message()),
                HasSubstr("policy.mean_weights has 11 values; expected 10"));
  }
  {
    v1::Policy m = msg;
    m.mutable_covariance_factor()->RemoveLast();
    EXPECT_THAT(std::string(PolicyFromProto(m).status().message()),
                HasSubstr("policy.covariance_factor has 14 values; expected 15"));
  }
  {
    v1::Policy m = msg;
    m.set_noise_variance(0);
    EXPECT_EQ(PolicyFromProto(m).status().code(), absl::StatusCode::kInvalidArgument);
  }
}

Rollout MakeRollout() {
  Rollout r;
  r.id = "w1-0001";
  r.worker_id = "w1";
  r.policy_version = 3;
  r.observations.resize(4, 2);
  r.observations << 0.5, -1.25, 1.0, 2.0, -3.5, 0.125, 4.0, 8.0;  // float-exact values
  r.actions.resize(3, 1);
  r.actions << 30, -0.5, 1.75;
  r.rewards.resize(3);
  r.rewards << -1.0 / 3.0, -2.5, 0.1;  // double precision kept
  r.clipped = {1, 0, 0};
  r.ended_by_reset = false;
  r.finished_unix_ms = 1797000000123;
  return r;
}

TEST(ConvertTest, RolloutRoundTrip) {
  const Rollout r = MakeRollout();
  v1::Rollout msg;
  RolloutToProto(r, 0xABCDu, &msg);
  EXPECT_EQ(msg.observations_size(), 8);
  EXPECT_EQ(msg.actions_size(), 3);
  EXPECT_EQ(msg.feature_map_fingerprint(), 0xABCDu);
  EXPECT_EQ(msg.finished_unix_ms(), 1797000000123);
  absl::StatusOr<Rollout> back = RolloutFromProto(msg, 2, 1);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->id, r.id);
  EXPECT_EQ(back->worker_id, r.worker_id);
  EXPECT_EQ(back->policy_version, 3);
  EXPECT_EQ(back->feature_map_fingerprint, 0xABCDu);  // the message's, into the struct
  EXPECT_EQ(back->observations, r.observations);
  EXPECT_EQ(back->actions, r.actions);
  EXPECT_EQ(back->rewards, r.rewards);
  EXPECT_EQ(back->clipped, r.clipped);
  EXPECT_EQ(back->raw_actions.size(), 0);  // none sent, none received
  EXPECT_FALSE(back->ended_by_reset);
  EXPECT_EQ(back->finished_unix_ms, 1797000000123);
  EXPECT_TRUE(back->Validate(2, 1, 10).ok());
}

TEST(ConvertTest, MeasurementsRoundTripRowMajor) {
  Rollout r = MakeRollout();
  r.measurement_names = {"theta", "torque"};
  r.measurements.resize(3, 2);
  r.measurements << -3.0, 0.5, -2.75, 1.0, -2.5, -1.25;  // exact in float
  v1::Rollout msg;
  RolloutToProto(r, 0, &msg);
  ASSERT_EQ(msg.measurements_size(), 6);
  EXPECT_EQ(msg.measurements(1), 0.5f);  // row 0, column 1
  EXPECT_EQ(msg.measurements(2), -2.75f);
  absl::StatusOr<Rollout> back = RolloutFromProto(msg, 2, 1);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->measurement_names, r.measurement_names);
  EXPECT_EQ(back->measurements, r.measurements);
  EXPECT_EQ(back->MeasurementIndex("torque"), 1);
  EXPECT_EQ(back->MeasurementIndex("theta_dot"), -1);

  v1::Rollout m = msg;
  m.add_measurements(0.f);
  EXPECT_THAT(std::string(RolloutFromProto(m, 2, 1).status().message()),
              HasSubstr("measurements has 7 values; expected 6 = 3 steps x 2 measurement_names"));
  m = msg;
  m.set_measurement_names(1, "has space");
  EXPECT_THAT(std::string(RolloutFromProto(m, 2, 1).status().message()),
              HasSubstr("measurement_names[1] 'has space' is not 1-64 printable characters"));
  m = msg;
  m.set_measurements(3, std::nanf(""));
  EXPECT_THAT(std::string(RolloutFromProto(m, 2, 1).status().message()),
              HasSubstr("measurements[1][1] is nan"));
}

TEST(ConvertTest, RawActionsRoundTripAndAreCheckedLikeActions) {
  Rollout r = MakeRollout();
  r.raw_actions.resize(3, 1);
  r.raw_actions << 41.5, -0.5, 1.75;  // the first step's draw was clipped to 30
  v1::Rollout msg;
  RolloutToProto(r, 0, &msg);
  ASSERT_EQ(msg.raw_actions_size(), 3);
  absl::StatusOr<Rollout> back = RolloutFromProto(msg, 2, 1);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->raw_actions, r.raw_actions);
  EXPECT_TRUE(back->Validate(2, 1).ok());
  v1::Rollout m = msg;
  m.add_raw_actions(0.f);
  EXPECT_THAT(std::string(RolloutFromProto(m, 2, 1).status().message()),
              HasSubstr("raw_actions has 4 values; expected 0 or 3 = 3 steps x 1 action dims"));
  m = msg;
  m.set_raw_actions(2, std::nanf(""));
  absl::StatusOr<Rollout> bad = RolloutFromProto(m, 2, 1);  // shapes only; values by Validate
  ASSERT_TRUE(bad.ok());
  EXPECT_THAT(std::string(bad->Validate(2, 1).message()), HasSubstr("raw_actions[2][0] is nan"));
  r.raw_actions.resize(2, 1);
  EXPECT_THAT(std::string(r.Validate(2, 1).message()),
              HasSubstr("raw_actions must be empty or 3 x 1 (steps x action dims), got 2 x 1"));
}

// Rewards up to 1e100 in magnitude pass (any unit works: the learner's dual moves eta with the
// rewards' range); beyond, the learner's squared Bellman errors near overflow, so refused.
TEST(RolloutValidateTest, RewardsUpToOneE100InMagnitudePass) {
  Rollout r = MakeRollout();
  r.rewards(1) = -Rollout::kMaxAbsReward;
  r.rewards(2) = Rollout::kMaxAbsReward;
  EXPECT_TRUE(r.Validate(2, 1).ok());
  r.rewards(2) = std::nextafter(Rollout::kMaxAbsReward, 1e300);
  EXPECT_THAT(std::string(r.Validate(2, 1).message()),
              HasSubstr("rewards[2] is 1.0000000000000002e+100; |reward| must be at most 1e100"));
  r.rewards(2) = -1.7e308;
  EXPECT_THAT(std::string(r.Validate(2, 1).message()), HasSubstr("rewards[2] is -1.7e+308;"));
}

TEST(RolloutValidateTest, MeasurementsNeedOneRowPerStepAndOneColumnPerName) {
  Rollout r = MakeRollout();
  ASSERT_TRUE(r.Validate(2, 1).ok());
  r.measurements = Eigen::MatrixXd::Zero(3, 1);
  EXPECT_THAT(std::string(r.Validate(2, 1).message()),
              HasSubstr("measurements is 3 x 1 but measurement_names is empty"));
  r.measurement_names = {"theta", "theta_dot"};
  EXPECT_THAT(std::string(r.Validate(2, 1).message()),
              HasSubstr("measurements must be 3 x 2 (steps x measurement names), got 3 x 1"));
  r.measurements = Eigen::MatrixXd::Zero(3, 2);
  EXPECT_TRUE(r.Validate(2, 1).ok());
  r.measurement_names.assign(17, "m");
  for (int i = 0; i < 17; ++i) r.measurement_names[i] += std::to_string(i);
  r.measurements = Eigen::MatrixXd::Zero(3, 17);
  EXPECT_THAT(std::string(r.Validate(2, 1).message()),
              HasSubstr("measurement_names has 17 names; at most 16"));
  r.measurement_names = {std::string(65, 'x')};
  r.measurements = Eigen::MatrixXd::Zero(3, 1);
  EXPECT_THAT(std::string(r.Validate(2, 1).message()), HasSubstr("is not 1-64 printable"));
}

TEST(ConvertTest, ObservationsTravelAsFloat) {
  Rollout r = MakeRollout();
  r.observations(0, 0) = 0.1;  // not a float
  v1::Rollout msg;
  RolloutToProto(r, 0, &msg);
  absl::StatusOr<Rollout> back = RolloutFromProto(msg, 2, 1);
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->observations(0, 0), static_cast<double>(0.1f));
}

TEST(ConvertTest, RejectsRolloutWithWrongShapes) {
  v1::Rollout msg;
  RolloutToProto(MakeRollout(), 0, &msg);
  EXPECT_THAT(std::string(RolloutFromProto(msg, 3, 1).status().message()),
              HasSubstr("observations has 8 values; expected 12 = (3 steps + 1) x 3"));
  EXPECT_THAT(std::string(RolloutFromProto(msg, 2, 2).status().message()),
              HasSubstr("actions has 3 values; expected 6 = 3 steps x 2 action dims"));
  v1::Rollout m = msg;
  m.add_clipped(true);
  EXPECT_THAT(std::string(RolloutFromProto(m, 2, 1).status().message()),
              HasSubstr("clipped has 4 values; expected 0 or 3"));
  m = msg;
  m.clear_rewards();
  EXPECT_THAT(std::string(RolloutFromProto(m, 2, 1).status().message()),
              HasSubstr("rewards is empty"));
}

}  // namespace
}  // namespace reps
