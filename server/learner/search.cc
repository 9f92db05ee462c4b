#include "server/learner/search.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace reps {
namespace {

double Finite(double v) { return std::isfinite(v) ? v : std::numeric_limits<double>::infinity(); }

}  // namespace

int CoordinateSearch(const std::function<double()>& objective,
                     const std::vector<SearchParameter>& parameters, const SearchOptions& options) {
  int evaluations = 0;
  auto eval = [&]() {
    ++evaluations;
    return Finite(objective());
  };
  double best = eval();
  for (int sweep = 0; sweep < options.sweeps; ++sweep) {
    for (const SearchParameter& p : parameters) {
      const double lo = std::log(p.lower), hi = std::log(p.upper);
      const double start = *p.value;
      double x0 = std::clamp(std::log(start), lo, hi);
      auto at = [&](double x) {
        *p.value = std::exp(x);
        return eval();
      };
      double step = std::log(options.initial_step);
      // Bracket: find a direction of improvement, then expand while it keeps improving.
      double fx0 = best;
      double xr = std::min(x0 + step, hi), xl = std::max(x0 - step, lo);
      double fr = xr > x0 ? at(xr) : std::numeric_limits<double>::infinity();
      double fl = xl < x0 ? at(xl) : std::numeric_limits<double>::infinity();
      double a, b, c, fb;  // bracket a < b < c with f(b) the smallest seen
      if (fx0 <= fr && fx0 <= fl) {
        a = xl;
        b = x0;
        c = xr;
        fb = fx0;
      } else {
        const double dir = fr < fl ? 1.0 : -1.0;
        double xb = dir > 0 ? xr : xl;
        fb = dir > 0 ? fr : fl;
        double xprev = x0;
        double xstop = xb;  // first point beyond the minimum, if found
        bool bracketed = false;
        for (int e = 0; e < options.max_expansions && !bracketed; ++e) {
          step *= 2.0;
          const double xn = std::clamp(xb + dir * step, lo, hi);
          if (xn == xb) break;
          const double fn = at(xn);
          if (fn < fb) {
            xprev = xb;
            xb = xn;
            fb = fn;
          } else {
            xstop = xn;
            bracketed = true;
          }
        }
        const double far = bracketed ? xstop : xb;
        a = std::min(xprev, far);
        c = std::max(xprev, far);
        b = xb;
      }
      // Golden-section refinement of the larger side of the bracket.
      for (int r = 0; r < options.refinements; ++r) {
        const double left = b - a, right = c - b;
        if (std::max(left, right) < 1e-3) break;
        const double x = left > right ? b - 0.381966 * left : b + 0.381966 * right;
        const double fxv = at(x);
        if (fxv < fb) {
          if (x < b) c = b; else a = b;
          b = x;
          fb = fxv;
        } else {
          if (x < b) a = x; else c = x;
        }
      }
      // Keep the start's exact value when nothing beat it (exp(log(x)) need not be x).
      *p.value = b == x0 ? start : std::exp(b);
      best = fb;
    }
  }
  return evaluations;
}

}  // namespace reps
