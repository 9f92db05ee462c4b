#include "client/runtime/rollout.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <string>

#include "absl/strings/str_cat.h"

namespace reps {
namespace {

absl::Status CheckFinite(const Eigen::MatrixXd& m, const char* field) {
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    for (Eigen::Index j = 0; j < m.cols(); ++j) {
      if (!std::isfinite(m(i, j))) {
        return absl::InvalidArgumentError(
            absl::StrCat(field, "[", i, "][", j, "] is ", m(i, j), "; every value must be finite"));
      }
    }
  }
  return absl::OkStatus();
}

// The shortest decimal that reads back as x (6 digits, as StrCat, when they do): a value just
// past a limit is not printed as the limit.
std::string AllDigits(double x) {
  char buf[32];
  for (int digits = 6; digits <= 17; ++digits) {
    std::snprintf(buf, sizeof buf, "%.*g", digits, x);
    if (std::strtod(buf, nullptr) == x) break;
  }
  return buf;
}

}  // namespace

absl::Status Rollout::Validate(int observation_dim, int action_dim, int max_steps) const {
  const Eigen::Index t = rewards.size();
  if (t < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("rollout '", id, "': rewards is empty; a roll-out needs at least one step"));
  }
  if (max_steps > 0 && t > max_steps) {
    return absl::InvalidArgumentError(absl::StrCat("rollout '", id, "': ", t,
                                                   " steps is longer than the maximum of ",
                                                   max_steps));
  }
  if (observations.rows() != t + 1 || observations.cols() != observation_dim) {
    return absl::InvalidArgumentError(absl::StrCat(
        "rollout '", id, "': observations must be ", t + 1, " x ", observation_dim,
        " (steps + 1 rows of the observation dims), got ", observations.rows(), " x ",
        observations.cols()));
  }
  if (actions.rows() != t || actions.cols() != action_dim) {
    return absl::InvalidArgumentError(absl::StrCat("rollout '", id, "': actions must be ", t,
                                                   " x ", action_dim, " (steps x action dims), got ",
                                                   actions.rows(), " x ", actions.cols()));
  }
  if (!clipped.empty() && static_cast<Eigen::Index>(clipped.size()) != t) {
    return absl::InvalidArgumentError(absl::StrCat("rollout '", id, "': clipped has ",
                                                   clipped.size(), " entries for ", t, " steps"));
  }
  if (absl::Status s = CheckFinite(observations, "observations"); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("rollout '", id, "': ", s.message()));
  }
  if (absl::Status s = CheckFinite(actions, "actions"); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("rollout '", id, "': ", s.message()));
  }
  if (absl::Status s = ValidateRawActions(); !s.ok()) return s;
  for (Eigen::Index i = 0; i < t; ++i) {
    if (!std::isfinite(rewards(i))) {
      return absl::InvalidArgumentError(absl::StrCat("rollout '", id, "': rewards[", i, "] is ",
                                                     rewards(i), "; every value must be finite"));
    }
    if (std::abs(rewards(i)) > kMaxAbsReward) {
      return absl::InvalidArgumentError(
          absl::StrCat("rollout '", id, "': rewards[", i, "] is ", AllDigits(rewards(i)),
                       "; |reward| must be at most 1e100 (in any unit: the learner does not "
                       "depend on the rewards' scale)"));
    }
  }
  return ValidateMeasurements();
}

absl::Status Rollout::ValidateRawActions() const {
  if (raw_actions.size() == 0) return absl::OkStatus();
  if (raw_actions.rows() != actions.rows() || raw_actions.cols() != actions.cols()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "rollout '", id, "': raw_actions must be empty or ", actions.rows(), " x ",
        actions.cols(), " (steps x action dims), got ", raw_actions.rows(), " x ",
        raw_actions.cols()));
  }
  if (absl::Status s = CheckFinite(raw_actions, "raw_actions"); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("rollout '", id, "': ", s.message()));
  }
  return absl::OkStatus();
}

absl::Status Rollout::ValidateMeasurements() const {
  const Eigen::Index t = rewards.size();
  const auto invalid = [this](const std::string& m) {
    return absl::InvalidArgumentError(absl::StrCat("rollout '", id, "': ", m));
  };
  if (measurement_names.empty()) {
    if (measurements.size() != 0) {
      return invalid(absl::StrCat("measurements is ", measurements.rows(), " x ",
                                  measurements.cols(), " but measurement_names is empty"));
    }
    return absl::OkStatus();
  }
  if (static_cast<int>(measurement_names.size()) > kMaxMeasurements) {
    return invalid(absl::StrCat("measurement_names has ", measurement_names.size(),
                                " names; at most ", kMaxMeasurements));
  }
  for (size_t i = 0; i < measurement_names.size(); ++i) {
    const std::string& n = measurement_names[i];
    bool printable = !n.empty() && n.size() <= 64;
    for (char c : n) printable = printable && c > ' ' && c < 127;
    if (!printable) {
      return invalid(absl::StrCat("measurement_names[", i, "] '", n,
                                  "' is not 1-64 printable characters without spaces"));
    }
    for (size_t j = 0; j < i; ++j) {
      if (measurement_names[j] == n) {
        return invalid(absl::StrCat("measurement_names[", i, "] '", n,
                                    "' repeats measurement_names[", j, "]"));
      }
    }
  }
  if (measurements.rows() != t ||
      measurements.cols() != static_cast<Eigen::Index>(measurement_names.size())) {
    return invalid(absl::StrCat("measurements must be ", t, " x ", measurement_names.size(),
                                " (steps x measurement names), got ", measurements.rows(), " x ",
                                measurements.cols()));
  }
  if (absl::Status s = CheckFinite(measurements, "measurements"); !s.ok()) {
    return invalid(std::string(s.message()));
  }
  return absl::OkStatus();
}

int Rollout::MeasurementIndex(const std::string& name) const {
  for (size_t i = 0; i < measurement_names.size(); ++i) {
    if (measurement_names[i] == name) return static_cast<int>(i);
  }
  return -1;
}

int CountTransitions(const std::vector<Rollout>& rollouts) {
  int n = 0;
  for (const Rollout& r : rollouts) n += r.steps();
  return n;
}

double ExpectedRolloutSteps(double gamma, int max_steps) {
  if (gamma >= 1.0) return max_steps > 0 ? max_steps : std::numeric_limits<double>::infinity();
  const double capped = max_steps > 0 ? std::pow(gamma, max_steps) : 0.0;
  return (1.0 - capped) / (1.0 - gamma);
}

double RolloutStepsStddev(double gamma, int max_steps) {
  if (gamma >= 1.0) return 0.0;
  if (max_steps <= 0) return std::sqrt(gamma) / (1.0 - gamma);
  // E[T^2] = sum_{k=1..max_steps} (2k - 1) gamma^(k-1): P(T >= k) = gamma^(k-1). The terms
  // fall geometrically, so the sum stops once they no longer change it.
  double second = 0.0, p = 1.0;
  for (int k = 1; k <= max_steps; ++k, p *= gamma) {
    const double term = (2.0 * k - 1.0) * p;
    second += term;
    if (term < 1e-17 * second) break;
  }
  const double mean = ExpectedRolloutSteps(gamma, max_steps);
  return std::sqrt(std::max(second - mean * mean, 0.0));
}

WindowSize ExpectedWindowSize(int window_rollouts, double gamma, int max_steps, int fixed_steps) {
  WindowSize w;
  if (fixed_steps > 0) {
    w.steps = max_steps > 0 ? std::min(fixed_steps, max_steps) : fixed_steps;
  } else {
    w.steps = ExpectedRolloutSteps(gamma, max_steps);
    w.steps_sd = RolloutStepsStddev(gamma, max_steps);
  }
  w.mean = window_rollouts * w.steps;
  w.sd = std::sqrt(static_cast<double>(window_rollouts)) * w.steps_sd;
  return w;
}

}  // namespace reps
