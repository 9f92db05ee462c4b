#include "server/learner/search.h"

#include <cmath>

#include "gtest/gtest.h"

namespace reps {
namespace {

TEST(SearchTest, FindsTheMinimumOfASeparableLogQuadratic) {
  double x = 1.0, y = 1.0;
  auto f = [&] {
    return std::pow(std::log(x / 3.0), 2) + 2 * std::pow(std::log(y / 0.1), 2);
  };
  SearchOptions o;
  o.sweeps = 2;
  o.refinements = 8;
  const int evals = CoordinateSearch(f, {{&x, 1e-3, 1e3}, {&y, 1e-3, 1e3}}, o);
  EXPECT_NEAR(std::log(x), std::log(3.0), 0.05);
  EXPECT_NEAR(std::log(y), std::log(0.1), 0.05);
  EXPECT_GT(evals, 4);
  EXPECT_LT(evals, 60);
}

TEST(SearchTest, StaysInsideTheBoundsAndStopsAtThem) {
  double x = 2.0;
  // Decreasing in x: the minimum over [0.5, 8] is the upper bound.
  CoordinateSearch([&] { return -x; }, {{&x, 0.5, 8.0}}, SearchOptions{});
  EXPECT_NEAR(x, 8.0, 1e-9);
  double z = 2.0;
  CoordinateSearch([&] { return z; }, {{&z, 0.5, 8.0}}, SearchOptions{});
  EXPECT_NEAR(z, 0.5, 1e-9);
}

TEST(SearchTest, NonFiniteValuesAreAvoided) {
  double x = 1.0;
  // +inf (failed fits) beyond 4: the minimum of (log x - log 10)^2 restricted to x <= 4 is 4.
  CoordinateSearch([&] { return x > 4.0 ? NAN : std::pow(std::log(x / 10.0), 2); },
                   {{&x, 1e-2, 1e2}}, SearchOptions{});
  EXPECT_LE(x, 4.0);
  EXPECT_GT(x, 2.0);
}

TEST(SearchTest, KeepsTheStartWhenItIsTheBest) {
  double x = 5.0;
  const double best = 0.0;
  CoordinateSearch([&] { return x == 5.0 ? best : 1.0; }, {{&x, 1e-2, 1e2}}, SearchOptions{});
  EXPECT_EQ(x, 5.0);
}

}  // namespace
}  // namespace reps
