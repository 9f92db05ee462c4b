#include "client/plot/phase_plot.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "client/plot/scatter_plot.h"

namespace reps {
namespace plot {

double SymmetricTorqueLimit(const std::vector<PhaseTrajectory>& trajectories) {
  double max_abs = 0.0;
  for (const PhaseTrajectory& t : trajectories) {
    for (double v : t.torque) {
      if (std::isfinite(v)) max_abs = std::max(max_abs, std::abs(v));
    }
  }
  return max_abs;
}

absl::Status WritePhasePlot(const std::vector<PhaseTrajectory>& trajectories,
                            const PhasePlotOptions& options, const std::string& path) {
  ScatterPlotOptions o;
  o.width = options.width;
  o.height = options.height;
  o.title = options.title;
  o.x.label = options.angle_label;
  o.y.label = options.velocity_label;
  o.colorbar_label = options.torque_label;
  o.colormap = ColorMap::kDiverging;
  for (size_t i = 0; i < trajectories.size(); ++i) {
    const PhaseTrajectory& t = trajectories[i];
    if (t.velocity.size() != t.angle.size() || t.torque.size() != t.angle.size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "phase plot: trajectory ", i, " has ", t.angle.size(), " angles, ", t.velocity.size(),
          " velocities and ", t.torque.size(), " torques; expected one of each per point"));
    }
  }
  const double max_abs = SymmetricTorqueLimit(trajectories);
  if (max_abs > 0) {  // symmetric about zero torque, so white means no torque
    o.value_min = -max_abs;
    o.value_max = max_abs;
  }
  ScatterPlot p(o);
  int groups = 0;
  for (const PhaseTrajectory& t : trajectories) {
    if (t.angle.empty()) continue;
    ColoredPoints g;
    g.x = t.angle;
    g.y = t.velocity;
    g.value = t.torque;
    g.marker_radius = 2.0;
    g.break_jump = t.angle_break_jump;
    g.y_break_jump = t.velocity_break_jump;
    if (absl::Status s = p.AddPoints(std::move(g)); !s.ok()) return s;
    ++groups;
  }
  if (groups == 0) return absl::InvalidArgumentError("phase plot: no trajectory has a point");
  return p.WritePng(path);
}

}  // namespace plot
}  // namespace reps
