// Small synthetic data sets for the learner tests: random transitions of a pendulum-like
// system with a periodic angle, built from the project's generator so every test is seeded.
#ifndef REPS_TESTS_SERVER_LEARNER_TEST_DATA_H_
#define REPS_TESTS_SERVER_LEARNER_TEST_DATA_H_

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "client/runtime/rng.h"
#include "client/runtime/rollout.h"

namespace reps::testing {

// A damped pendulum with torque a, state [theta, theta_dot], 0.05 s Euler steps with noise;
// reward -theta^2 - 0.1 theta_dot^2 (theta wrapped to [-pi, pi)). Roll-outs end with
// probability 1 - gamma after each step, capped at max_steps.
inline std::vector<Rollout> PendulumRollouts(int num_rollouts, uint64_t seed, double gamma = 0.9,
                                             int max_steps = 60, double action_std = 2.0) {
  Rng rng(seed);
  std::vector<Rollout> out;
  for (int r = 0; r < num_rollouts; ++r) {
    std::vector<Eigen::Vector2d> s;
    std::vector<double> a, rew;
    Eigen::Vector2d x(rng.Uniform(-M_PI, M_PI), rng.Normal(0.0, 0.5));
    s.push_back(x);
    for (int t = 0; t < max_steps; ++t) {
      const double u = std::clamp(rng.Normal(0.0, action_std), -5.0, 5.0);
      const double th = std::remainder(x(0), 2 * M_PI);
      rew.push_back(-th * th - 0.1 * x(1) * x(1) - 0.01 * u * u);
      Eigen::Vector2d nx;
      nx(1) = x(1) + 0.05 * (9.81 * std::sin(x(0)) + u - 0.2 * x(1)) + 0.05 * rng.Normal();
      nx(0) = std::remainder(x(0) + 0.05 * nx(1), 2 * M_PI);
      a.push_back(u);
      s.push_back(nx);
      x = nx;
      if (rng.Uniform() > gamma) break;
    }
    Rollout ro;
    ro.id = "r" + std::to_string(r);
    const int steps = static_cast<int>(a.size());
    ro.observations.resize(steps + 1, 2);
    for (int t = 0; t <= steps; ++t) ro.observations.row(t) = s[t].transpose();
    ro.actions = Eigen::Map<Eigen::VectorXd>(a.data(), steps);
    ro.rewards = Eigen::Map<Eigen::VectorXd>(rew.data(), steps);
    out.push_back(std::move(ro));
  }
  return out;
}

// Random matrix with entries N(0, scale^2).
inline Eigen::MatrixXd RandomMatrix(int rows, int cols, Rng& rng, double scale = 1.0) {
  Eigen::MatrixXd m(rows, cols);
  for (int i = 0; i < rows; ++i) {
    for (int j = 0; j < cols; ++j) m(i, j) = scale * rng.Normal();
  }
  return m;
}

}  // namespace reps::testing

#endif  // REPS_TESTS_SERVER_LEARNER_TEST_DATA_H_
