// The phase-space plot of the paper's Fig. 8a: trajectories in (angle, angular velocity), each a
// line whose colour is the applied torque, on a diverging colour map symmetric about zero. Used
// by the robot bridge's live view (from its own measurements) and by `reps-cli rollouts
// phase-plot` (from the roll-outs stored on the learner).
#ifndef REPS_CLIENT_PLOT_PHASE_PLOT_H_
#define REPS_CLIENT_PLOT_PHASE_PLOT_H_

#include <limits>
#include <string>
#include <vector>

#include "absl/status/status.h"

namespace reps {
namespace plot {

// One trajectory; the three vectors have one entry per point. Its line is broken where the x or
// the y value jumps by more than that axis's break jump (a wrapped angle): pi on the angle suits
// both a wrapped pendulum angle and a joint that cannot turn half a circle in one step; infinity
// never breaks (a velocity, or an angle that does not wrap). angle_break_jump is x's and
// velocity_break_jump y's, whatever they carry: reps-cli --phase can put an angle on y, and sets
// pi on whichever axis carries theta or a periodic observation.
struct PhaseTrajectory {
  std::vector<double> angle;     // x: rad
  std::vector<double> velocity;  // y: rad/s
  std::vector<double> torque;    // colour: N m
  double angle_break_jump = 3.14159265358979323846;
  double velocity_break_jump = std::numeric_limits<double>::infinity();
};

struct PhasePlotOptions {
  std::string title = "phase space (colour: torque)";
  std::string angle_label = "theta [rad] (0 upright, -pi hanging)";
  std::string velocity_label = "theta_dot [rad/s]";
  std::string torque_label = "applied torque [N m]";
  int width = 900;
  int height = 650;
};

// The colour scale: [-m, m] with m the largest finite |torque| (so zero torque is the map's
// neutral middle), or 0 when there is no non-zero torque (then the plot picks its own).
double SymmetricTorqueLimit(const std::vector<PhaseTrajectory>& trajectories);

// Writes the PNG (atomically). InvalidArgument if no trajectory has a point or a trajectory's
// vectors differ in length; the writer's error otherwise.
absl::Status WritePhasePlot(const std::vector<PhaseTrajectory>& trajectories,
                            const PhasePlotOptions& options, const std::string& path);

}  // namespace plot
}  // namespace reps

#endif  // REPS_CLIENT_PLOT_PHASE_PLOT_H_
