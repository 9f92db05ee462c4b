// The learner's view of a window of roll-outs: transitions (s_i, a_i, r_i, s'_i) with, for
// every transition, the row of s_i and s'_i in the matrix of all observed states (the set S~ of
// Eq. 8, in which s'_t of a roll-out is s_{t+1}), the initial states, and which roll-out each
// transition belongs to (for the roll-out-wise cross-validation folds of Sec. 2.6).
#ifndef REPS_SERVER_LEARNER_WINDOW_H_
#define REPS_SERVER_LEARNER_WINDOW_H_

#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "client/runtime/rollout.h"

namespace reps {

struct TransitionData {
  Eigen::MatrixXd states;        // n x state dims: s_i
  Eigen::MatrixXd actions;       // n x action dims: a_i, as applied (after clipping)
  // n x action dims: what the policy fit regresses on, the Gaussian draws before clipping
  // where the roll-out recorded them (Rollout::raw_actions), else a_i.
  Eigen::MatrixXd policy_actions;
  Eigen::VectorXd rewards;       // n: r_i
  Eigen::MatrixXd all_states;    // M x state dims: every observation of every roll-out
  std::vector<int> state_row;    // n: row of s_i in all_states
  std::vector<int> next_row;     // n: row of s'_i in all_states
  std::vector<int> initial_row;  // one per roll-out: row of its initial state
  std::vector<int> rollout;      // n: index of the roll-out transition i belongs to
  int num_rollouts = 0;

  int size() const { return static_cast<int>(rewards.size()); }
  // n x (state + action dims): [s_i, a_i] (the embedding's inputs).
  Eigen::MatrixXd StateActions() const;
  // The transitions of the given roll-outs only (indices into 0..num_rollouts-1), re-indexed
  // in increasing roll-out order.
  TransitionData Subset(const std::vector<int>& rollouts) const;
  // The given transitions only (indices into 0..size()-1, any order: kept in increasing
  // order), with every roll-out's states, initial state and index kept. A roll-out's kept
  // transitions stay contiguous and in time order, but need not be all of its steps, so
  // ReturnsToGo() of such a subset is not a return.
  TransitionData SubsetTransitions(const std::vector<int>& transitions) const;
  // The given transitions only, and only the states they use: their s_i and s'_i and the
  // initial states of the roll-outs they belong to (roll-outs with none are dropped,
  // re-indexed in increasing order; each keeps its rows contiguous, initial state first). The
  // data of Sec. 3.3's sub-sampling baseline: everything outside the subset is ignored.
  TransitionData CompactSubset(const std::vector<int>& transitions) const;
  // n: r_i + r_{i+1} + ... up to the last transition of i's roll-out (undiscounted: with the
  // reset probability 1 - gamma after every step this is an unbiased sample of the discounted
  // value of s_i under the policy that collected the roll-out).
  Eigen::VectorXd ReturnsToGo() const;
  // Rows of `m` selected by `rows`.
  static Eigen::MatrixXd Rows(const Eigen::MatrixXd& m, const std::vector<int>& rows);
};

// Validates every roll-out against the layout (shapes, finiteness, at least one step) and
// flattens them. InvalidArgument names the roll-out, field and value.
absl::StatusOr<TransitionData> FlattenWindow(const std::vector<Rollout>& window, int state_dim,
                                             int action_dim);

// Two folds by roll-out: even-indexed and odd-indexed roll-outs.
std::vector<std::vector<int>> TwoFolds(int num_rollouts);
// k folds by roll-out, interleaved: roll-out r is in fold r mod k (k in [2, num_rollouts];
// Folds(n, 2) == TwoFolds(n)).
std::vector<std::vector<int>> Folds(int num_rollouts, int k);
// k folds by transition, interleaved: transition i is in fold i mod k (k in [2, size]), so
// consecutive steps of a roll-out are in different folds.
std::vector<std::vector<int>> TransitionFolds(int num_transitions, int k);

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_WINDOW_H_
