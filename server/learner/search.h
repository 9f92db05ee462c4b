// Derivative-free minimisation of the cross-validation objectives of Sec. 2.6: coordinate
// sweeps of a bracketing line search in log space for positive hyper-parameters (bandwidths,
// regularisers, variances). Deterministic; evaluations are counted for the diagnostics.
#ifndef REPS_SERVER_LEARNER_SEARCH_H_
#define REPS_SERVER_LEARNER_SEARCH_H_

#include <functional>
#include <vector>

namespace reps {

struct SearchParameter {
  double* value;   // current value, > 0; updated in place
  double lower;    // bounds, 0 < lower < upper
  double upper;
};

struct SearchOptions {
  int sweeps = 2;             // passes over all parameters
  double initial_step = 2.0;  // first bracketing factor (step in log space = log(initial_step))
  int max_expansions = 5;     // doublings of the step while the objective keeps improving
  int refinements = 3;        // golden-section steps inside the final bracket
};

// Minimises objective() over the parameters (read through their pointers) and leaves the best
// values found in place. Non-finite objective values count as +infinity. Returns the number of
// objective evaluations.
int CoordinateSearch(const std::function<double()>& objective,
                     const std::vector<SearchParameter>& parameters, const SearchOptions& options);

}  // namespace reps

#endif  // REPS_SERVER_LEARNER_SEARCH_H_
