#include "sim/environment.h"

namespace reps {

std::vector<int> Environment::bandwidth_groups() const {
  std::vector<int> groups(observation_dim());
  for (int d = 0; d < observation_dim(); ++d) groups[d] = d;
  return groups;
}

}  // namespace reps
