// Roll-outs of the paper's pendulum (Sec. 3.5) under a random Gaussian policy, generated inside
// the benchmark so that it does not depend on the simulators: l = 0.5, m = 10, k = 0.25,
// 20 Hz control with 10 RK4 sub-steps, |a| <= 30, control noise N(0, 1/dt), reward
// -10 theta^2 - 0.1 theta_dot^2 - 1e-3 a^2 with theta in [-pi/2, 3pi/2), reset probability 0.02.
#ifndef REPS_TESTS_PERF_PENDULUM_DATA_H_
#define REPS_TESTS_PERF_PENDULUM_DATA_H_

#include <algorithm>
#include <cmath>
#include <vector>

#include "client/runtime/rng.h"
#include "client/runtime/rollout.h"

namespace reps::bench {

inline double WrapAngle(double th) {
  return std::fmod(std::fmod(th + 0.5 * M_PI, 2 * M_PI) + 2 * M_PI, 2 * M_PI) - 0.5 * M_PI;
}

// Roll-outs until at least `min_transitions` transitions are collected (at least `rollouts`).
inline std::vector<Rollout> PendulumWindow(int rollouts, int min_transitions, double action_std,
                                           uint64_t seed) {
  constexpr double kL = 0.5, kM = 10.0, kK = 0.25, kG = 9.81, kDt = 0.05;
  auto accel = [&](double th, double thd, double a) {
    return (kG * kL * kM * std::sin(th) + a - kK * thd) / (kM * kL * kL / 3.0);
  };
  Rng rng(seed);
  std::vector<Rollout> out;
  int total = 0;
  while (static_cast<int>(out.size()) < rollouts || total < min_transitions) {
    std::vector<double> obs, act, rew;
    double th = rng.Uniform(-0.5 * M_PI, 1.5 * M_PI), thd = 0.0;
    obs.insert(obs.end(), {th, thd});
    for (int t = 0; t < 2000; ++t) {
      const double a = std::clamp(rng.Normal(0.0, action_std), -30.0, 30.0);
      const double u = a + rng.Normal(0.0, std::sqrt(1.0 / kDt));
      for (int k = 0; k < 10; ++k) {  // RK4
        const double h = kDt / 10;
        const double k1t = thd, k1v = accel(th, thd, u);
        const double k2t = thd + 0.5 * h * k1v, k2v = accel(th + 0.5 * h * k1t, thd + 0.5 * h * k1v, u);
        const double k3t = thd + 0.5 * h * k2v, k3v = accel(th + 0.5 * h * k2t, thd + 0.5 * h * k2v, u);
        const double k4t = thd + h * k3v, k4v = accel(th + h * k3t, thd + h * k3v, u);
        th += h / 6 * (k1t + 2 * k2t + 2 * k3t + k4t);
        thd += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
      }
      th = WrapAngle(th);
      rew.push_back(-10 * th * th - 0.1 * thd * thd - 1e-3 * a * a);
      act.push_back(a);
      obs.insert(obs.end(), {th, thd});
      if (rng.Uniform() < 0.02) break;
    }
    Rollout r;
    const int steps = static_cast<int>(act.size());
    r.observations = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>>(
        obs.data(), steps + 1, 2);
    r.actions = Eigen::Map<Eigen::VectorXd>(act.data(), steps);
    r.rewards = Eigen::Map<Eigen::VectorXd>(rew.data(), steps);
    total += steps;
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace reps::bench

#endif  // REPS_TESTS_PERF_PENDULUM_DATA_H_
