#include "client/runtime/held_draw_policy.h"

#include <cmath>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace reps {

absl::StatusOr<std::unique_ptr<HeldDrawPolicy>> HeldDrawPolicy::Create(
    std::shared_ptr<const Policy> inner, int hold, uint64_t seed) {
  if (inner == nullptr) return absl::InvalidArgumentError("HeldDrawPolicy: inner policy is null");
  if (hold < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("HeldDrawPolicy: hold must be >= 1 step, got ", hold));
  }
  return std::unique_ptr<HeldDrawPolicy>(new HeldDrawPolicy(std::move(inner), hold, seed));
}

void HeldDrawPolicy::Evaluate(const Eigen::Ref<const Eigen::VectorXd>& s, Eigen::VectorXd* mean,
                              double* variance) const {
  if (calls_ % hold_ == 0) {
    double v = 0.0;
    inner_->Evaluate(s, &held_, &v);
    const double sd = std::sqrt(v);
    for (Eigen::Index a = 0; a < held_.size(); ++a) held_(a) += sd * rng_.Normal();
  }
  ++calls_;
  *mean = held_;
  *variance = 0.0;
}

}  // namespace reps
