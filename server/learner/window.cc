#include "server/learner/window.h"

#include <algorithm>

#include "absl/strings/str_cat.h"

namespace reps {

Eigen::MatrixXd TransitionData::Rows(const Eigen::MatrixXd& m, const std::vector<int>& rows) {
  Eigen::MatrixXd out(rows.size(), m.cols());
  for (std::size_t i = 0; i < rows.size(); ++i) out.row(i) = m.row(rows[i]);
  return out;
}

absl::StatusOr<TransitionData> FlattenWindow(const std::vector<Rollout>& window, int state_dim,
                                             int action_dim) {
  if (window.empty()) {
    return absl::InvalidArgumentError("window: no roll-outs; an update needs at least one");
  }
  int n = 0, m = 0;
  for (std::size_t k = 0; k < window.size(); ++k) {
    if (absl::Status s = window[k].Validate(state_dim, action_dim); !s.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("window[", k, "]: ", s.message()));
    }
    n += window[k].steps();
    m += window[k].steps() + 1;
  }
  TransitionData d;
  d.num_rollouts = static_cast<int>(window.size());
  d.states.resize(n, state_dim);
  d.actions.resize(n, action_dim);
  d.policy_actions.resize(n, action_dim);
  d.rewards.resize(n);
  d.all_states.resize(m, state_dim);
  d.state_row.resize(n);
  d.next_row.resize(n);
  d.rollout.resize(n);
  int i = 0, row = 0;
  for (std::size_t k = 0; k < window.size(); ++k) {
    const Rollout& r = window[k];
    d.initial_row.push_back(row);
    d.all_states.middleRows(row, r.steps() + 1) = r.observations;
    for (int t = 0; t < r.steps(); ++t, ++i) {
      d.states.row(i) = r.observations.row(t);
      d.actions.row(i) = r.actions.row(t);
      d.policy_actions.row(i) = r.raw_actions.size() != 0 ? r.raw_actions.row(t) : r.actions.row(t);
      d.rewards(i) = r.rewards(t);
      d.state_row[i] = row + t;
      d.next_row[i] = row + t + 1;
      d.rollout[i] = static_cast<int>(k);
    }
    row += r.steps() + 1;
  }
  return d;
}

Eigen::VectorXd TransitionData::ReturnsToGo() const {
  // A roll-out's transitions are contiguous and in time order (FlattenWindow, Subset).
  Eigen::VectorXd g(size());
  double sum = 0.0;
  for (int i = size() - 1; i >= 0; --i) {
    if (i + 1 == size() || rollout[i + 1] != rollout[i]) sum = 0.0;
    sum += rewards(i);
    g(i) = sum;
  }
  return g;
}

namespace {

// `d` holds some of `from`'s transitions (SubsetTransitions, so its rows and roll-outs are still
// `from`'s). Keeps the roll-outs with keep_rollout[k] >= 0 (their new indices, increasing in k)
// and the all_states rows marked in `used`, in their original order, so each kept roll-out's rows
// stay contiguous; renumbers d's rows and roll-outs to match.
void KeepRolloutsAndRows(const TransitionData& from, const std::vector<int>& keep_rollout,
                         const std::vector<char>& used, TransitionData* d) {
  std::vector<int> state_map(from.all_states.rows(), -1), rows;
  for (int r = 0; r < static_cast<int>(from.all_states.rows()); ++r) {
    if (!used[r]) continue;
    state_map[r] = static_cast<int>(rows.size());
    rows.push_back(r);
  }
  d->all_states = TransitionData::Rows(from.all_states, rows);
  for (int& r : d->state_row) r = state_map[r];
  for (int& r : d->next_row) r = state_map[r];
  for (int& k : d->rollout) k = keep_rollout[k];
  d->initial_row.clear();
  for (int k = 0; k < from.num_rollouts; ++k) {
    if (keep_rollout[k] >= 0) d->initial_row.push_back(state_map[from.initial_row[k]]);
  }
  d->num_rollouts = static_cast<int>(d->initial_row.size());
}

}  // namespace

TransitionData TransitionData::Subset(const std::vector<int>& selection) const {
  // Roll-out k owns all_states rows [initial_row[k], next initial_row) and its transitions;
  // the subset keeps the roll-outs in increasing order so that this stays true.
  std::vector<int> rollouts = selection;
  std::sort(rollouts.begin(), rollouts.end());
  rollouts.erase(std::unique(rollouts.begin(), rollouts.end()), rollouts.end());
  std::vector<int> keep_rollout(num_rollouts, -1);
  for (std::size_t j = 0; j < rollouts.size(); ++j) keep_rollout[rollouts[j]] = static_cast<int>(j);
  std::vector<char> used(static_cast<std::size_t>(all_states.rows()), 0);
  for (int k = 0; k < num_rollouts; ++k) {
    if (keep_rollout[k] < 0) continue;
    const int begin = initial_row[k];
    const int end = k + 1 < num_rollouts ? initial_row[k + 1] : static_cast<int>(all_states.rows());
    std::fill(used.begin() + begin, used.begin() + end, 1);
  }
  std::vector<int> trans;
  for (int i = 0; i < size(); ++i) {
    if (keep_rollout[rollout[i]] >= 0) trans.push_back(i);
  }
  // Those roll-outs' transitions, then only their states, renumbered.
  TransitionData d = SubsetTransitions(trans);
  KeepRolloutsAndRows(*this, keep_rollout, used, &d);
  return d;
}

TransitionData TransitionData::SubsetTransitions(const std::vector<int>& transitions) const {
  std::vector<int> trans = transitions;
  std::sort(trans.begin(), trans.end());
  trans.erase(std::unique(trans.begin(), trans.end()), trans.end());
  TransitionData d;
  d.num_rollouts = num_rollouts;
  d.all_states = all_states;
  d.initial_row = initial_row;
  d.states = Rows(states, trans);
  d.actions = Rows(actions, trans);
  d.policy_actions = Rows(policy_actions, trans);
  d.rewards.resize(trans.size());
  for (std::size_t j = 0; j < trans.size(); ++j) {
    const int i = trans[j];
    d.rewards(j) = rewards(i);
    d.state_row.push_back(state_row[i]);
    d.next_row.push_back(next_row[i]);
    d.rollout.push_back(rollout[i]);
  }
  return d;
}

Eigen::MatrixXd TransitionData::StateActions() const {
  Eigen::MatrixXd sa(size(), states.cols() + actions.cols());
  sa << states, actions;
  return sa;
}

TransitionData TransitionData::CompactSubset(const std::vector<int>& transitions) const {
  TransitionData d = SubsetTransitions(transitions);
  std::vector<int> keep_rollout(num_rollouts, -1);
  std::vector<char> used(static_cast<std::size_t>(all_states.rows()), 0);
  for (int j = 0; j < d.size(); ++j) {
    keep_rollout[d.rollout[j]] = 0;
    used[d.state_row[j]] = 1;
    used[d.next_row[j]] = 1;
  }
  int kept = 0;
  for (int k = 0; k < num_rollouts; ++k) {
    if (keep_rollout[k] < 0) continue;
    keep_rollout[k] = kept++;
    used[initial_row[k]] = 1;
  }
  KeepRolloutsAndRows(*this, keep_rollout, used, &d);
  return d;
}

std::vector<std::vector<int>> TwoFolds(int num_rollouts) { return Folds(num_rollouts, 2); }

std::vector<std::vector<int>> Folds(int num_rollouts, int k) {
  std::vector<std::vector<int>> folds(k);
  for (int r = 0; r < num_rollouts; ++r) folds[r % k].push_back(r);
  return folds;
}

std::vector<std::vector<int>> TransitionFolds(int num_transitions, int k) {
  std::vector<std::vector<int>> folds(std::max(k, 1));
  for (int i = 0; i < num_transitions; ++i) folds[i % folds.size()].push_back(i);
  return folds;
}

}  // namespace reps
