#include "server/learner/window.h"

#include <cmath>
#include <set>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/learner/test_data.h"

namespace reps {
namespace {

using ::testing::HasSubstr;

TEST(WindowTest, FlattensTransitionsWithRowsOfSampledStates) {
  const auto rollouts = testing::PendulumRollouts(3, 1, 0.8, 10);
  auto data = FlattenWindow(rollouts, 2, 1);
  ASSERT_TRUE(data.ok()) << data.status();
  EXPECT_EQ(data->size(), CountTransitions(rollouts));
  EXPECT_EQ(data->num_rollouts, 3);
  EXPECT_EQ(data->all_states.rows(), data->size() + 3);
  for (int i = 0; i < data->size(); ++i) {
    EXPECT_EQ(data->all_states.row(data->state_row[i]), data->states.row(i));
    EXPECT_EQ(data->next_row[i], data->state_row[i] + 1);
  }
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(data->all_states.row(data->initial_row[k]), rollouts[k].observations.row(0));
  }
}

TEST(WindowTest, SubsetKeepsOnlyTheChosenRolloutsConsistently) {
  const auto rollouts = testing::PendulumRollouts(5, 2, 0.8, 10);
  auto data = FlattenWindow(rollouts, 2, 1);
  ASSERT_TRUE(data.ok());
  const TransitionData sub = data->Subset({3, 1});
  EXPECT_EQ(sub.num_rollouts, 2);
  EXPECT_EQ(sub.size(), rollouts[1].steps() + rollouts[3].steps());
  for (int i = 0; i < sub.size(); ++i) {
    EXPECT_EQ(sub.all_states.row(sub.state_row[i]), sub.states.row(i));
  }
  // Roll-outs are kept in increasing order: roll-out 1 first.
  EXPECT_EQ(sub.all_states.row(sub.initial_row[0]), rollouts[1].observations.row(0));
  EXPECT_EQ(sub.all_states.row(sub.initial_row[1]), rollouts[3].observations.row(0));
  EXPECT_EQ(sub.rollout.front(), 0);
  EXPECT_EQ(sub.rollout.back(), 1);
}

TEST(WindowTest, SubsetTransitionsKeepsEveryStateAndOnlyTheChosenTransitions) {
  const auto rollouts = testing::PendulumRollouts(3, 4, 0.8, 10);
  auto data = FlattenWindow(rollouts, 2, 1);
  ASSERT_TRUE(data.ok());
  ASSERT_GE(data->size(), 6);
  const int last = data->size() - 1;
  // Any order and repeats: kept once each, in increasing order.
  const TransitionData sub = data->SubsetTransitions({last, 1, 4, 1});
  ASSERT_EQ(sub.size(), 3);
  EXPECT_EQ(sub.num_rollouts, data->num_rollouts);
  EXPECT_EQ(sub.all_states, data->all_states);
  EXPECT_EQ(sub.initial_row, data->initial_row);
  const std::vector<int> kept = {1, 4, last};
  for (int j = 0; j < 3; ++j) {
    const int i = kept[j];
    EXPECT_EQ(sub.states.row(j), data->states.row(i));
    EXPECT_EQ(sub.actions.row(j), data->actions.row(i));
    EXPECT_EQ(sub.policy_actions.row(j), data->policy_actions.row(i));
    EXPECT_EQ(sub.rewards(j), data->rewards(i));
    EXPECT_EQ(sub.all_states.row(sub.state_row[j]), data->states.row(i));
    EXPECT_EQ(sub.all_states.row(sub.next_row[j]), data->all_states.row(data->next_row[i]));
    EXPECT_EQ(sub.rollout[j], data->rollout[i]);
  }
}

TEST(WindowTest, CompactSubsetKeepsOnlyTheChosenTransitionsAndTheStatesTheyUse) {
  const auto rollouts = testing::PendulumRollouts(3, 4, 0.8, 10);
  auto data = FlattenWindow(rollouts, 2, 1);
  ASSERT_TRUE(data.ok());
  const int last = data->size() - 1;
  ASSERT_EQ(data->rollout[1], 0);
  ASSERT_EQ(data->rollout[last], 2);
  ASSERT_EQ(data->num_rollouts, 3);
  // Transitions of roll-outs 0 and 2 only: roll-out 1 is dropped.
  const TransitionData sub = data->CompactSubset({last, 1});
  ASSERT_EQ(sub.size(), 2);
  EXPECT_EQ(sub.num_rollouts, 2);
  EXPECT_EQ(sub.rollout, (std::vector<int>{0, 1}));
  // s_i, s'_i of each and the two initial states, nothing else.
  std::set<int> used = {data->state_row[1], data->next_row[1], data->state_row[last],
                        data->next_row[last], data->initial_row[0], data->initial_row[2]};
  EXPECT_EQ(sub.all_states.rows(), static_cast<Eigen::Index>(used.size()));
  const std::vector<int> kept = {1, last};
  for (int j = 0; j < 2; ++j) {
    const int i = kept[j];
    EXPECT_EQ(sub.states.row(j), data->states.row(i));
    EXPECT_EQ(sub.rewards(j), data->rewards(i));
    EXPECT_EQ(sub.all_states.row(sub.state_row[j]), data->states.row(i));
    EXPECT_EQ(sub.all_states.row(sub.next_row[j]), data->all_states.row(data->next_row[i]));
  }
  EXPECT_EQ(sub.all_states.row(sub.initial_row[0]), rollouts[0].observations.row(0));
  EXPECT_EQ(sub.all_states.row(sub.initial_row[1]), rollouts[2].observations.row(0));
  // Each roll-out's rows stay contiguous, initial state first, so the folds' Subset works.
  EXPECT_EQ(sub.initial_row[0], 0);
  EXPECT_LT(sub.initial_row[0], sub.initial_row[1]);
  const TransitionData second = sub.Subset({1});
  ASSERT_EQ(second.size(), 1);
  EXPECT_EQ(second.states.row(0), data->states.row(last));
  EXPECT_EQ(second.all_states.row(second.next_row[0]), data->all_states.row(data->next_row[last]));
  EXPECT_EQ(second.all_states.row(second.initial_row[0]), rollouts[2].observations.row(0));
}

TEST(WindowTest, PolicyActionsAreTheDrawsWhereRecordedElseTheAppliedActions) {
  auto rollouts = testing::PendulumRollouts(3, 4, 0.8, 10);
  rollouts[1].raw_actions = rollouts[1].actions.array() + 100.0;  // recognisable draws
  auto data = FlattenWindow(rollouts, 2, 1);
  ASSERT_TRUE(data.ok()) << data.status();
  for (int i = 0; i < data->size(); ++i) {
    const double offset = data->rollout[i] == 1 ? 100.0 : 0.0;
    EXPECT_EQ(data->policy_actions(i, 0), data->actions(i, 0) + offset) << "transition " << i;
  }
  const TransitionData sub = data->Subset({1});
  ASSERT_EQ(sub.policy_actions.rows(), sub.size());
  EXPECT_EQ(sub.policy_actions, (sub.actions.array() + 100.0).matrix());
  rollouts[2].raw_actions = Eigen::MatrixXd::Zero(1, 1);
  EXPECT_THAT(std::string(FlattenWindow(rollouts, 2, 1).status().message()),
              HasSubstr("window[2]: rollout 'r2': raw_actions must be empty or"));
}

TEST(WindowTest, ReturnsToGoSumEachRolloutsRemainingRewards) {
  const auto rollouts = testing::PendulumRollouts(4, 3, 0.8, 10);
  auto data = FlattenWindow(rollouts, 2, 1);
  ASSERT_TRUE(data.ok());
  // Also on a subset, whose roll-outs are re-indexed.
  for (const TransitionData& d : {*data, data->Subset({3, 0})}) {
    const std::vector<Rollout> kept =
        d.num_rollouts == 4 ? rollouts : std::vector<Rollout>{rollouts[0], rollouts[3]};
    const Eigen::VectorXd g = d.ReturnsToGo();
    ASSERT_EQ(g.size(), d.size());
    int i = 0;
    for (const Rollout& r : kept) {
      for (int t = 0; t < r.steps(); ++t, ++i) {
        double want = 0;
        for (int u = t; u < r.steps(); ++u) want += r.rewards(u);
        EXPECT_NEAR(g(i), want, 1e-12 * (1 + std::abs(want))) << "transition " << i;
      }
    }
    EXPECT_EQ(i, d.size());
  }
}

TEST(WindowTest, RejectsEmptyWindowsAndBadRollouts) {
  EXPECT_THAT(std::string(FlattenWindow({}, 2, 1).status().message()),
              HasSubstr("no roll-outs"));
  auto rollouts = testing::PendulumRollouts(2, 3, 0.8, 10);
  rollouts[1].rewards(0) = std::nan("");
  EXPECT_THAT(std::string(FlattenWindow(rollouts, 2, 1).status().message()),
              HasSubstr("window[1]: rollout 'r1': rewards[0] is nan"));
  EXPECT_THAT(std::string(FlattenWindow(testing::PendulumRollouts(1, 3), 3, 1).status().message()),
              HasSubstr("observations must be"));
}

TEST(WindowTest, TwoFoldsAlternateRollouts) {
  const auto folds = TwoFolds(5);
  EXPECT_EQ(folds[0], (std::vector<int>{0, 2, 4}));
  EXPECT_EQ(folds[1], (std::vector<int>{1, 3}));
}

TEST(WindowTest, KFoldsInterleaveRolloutsAndTwoAreTwoFolds) {
  const auto folds = Folds(7, 3);
  ASSERT_EQ(folds.size(), 3u);
  EXPECT_EQ(folds[0], (std::vector<int>{0, 3, 6}));
  EXPECT_EQ(folds[1], (std::vector<int>{1, 4}));
  EXPECT_EQ(folds[2], (std::vector<int>{2, 5}));
  EXPECT_EQ(Folds(9, 2), TwoFolds(9));
  const auto loo = Folds(4, 4);
  for (int r = 0; r < 4; ++r) EXPECT_EQ(loo[r], (std::vector<int>{r}));
}

TEST(WindowTest, TransitionFoldsInterleaveSteps) {
  const auto folds = TransitionFolds(7, 3);
  ASSERT_EQ(folds.size(), 3u);
  EXPECT_EQ(folds[0], (std::vector<int>{0, 3, 6}));
  EXPECT_EQ(folds[1], (std::vector<int>{1, 4}));
  EXPECT_EQ(folds[2], (std::vector<int>{2, 5}));
}

}  // namespace
}  // namespace reps
