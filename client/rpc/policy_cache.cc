#include "client/rpc/policy_cache.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "client/rpc/convert.h"

namespace reps {

absl::Status PolicyCacheOptions::Validate() const {
  if (experiment.empty()) return absl::InvalidArgumentError("experiment is empty");
  if (expected_state_dim < -1 || expected_state_dim == 0) {
    return absl::InvalidArgumentError(absl::StrCat("expected_state_dim = ", expected_state_dim,
                                                   ": must be >= 1, or -1 (not checked)"));
  }
  if (expected_action_dim < -1 || expected_action_dim == 0) {
    return absl::InvalidArgumentError(absl::StrCat("expected_action_dim = ", expected_action_dim,
                                                   ": must be >= 1, or -1 (not checked)"));
  }
  return absl::OkStatus();
}

PolicyCache::PolicyCache(LearnerClient* client, PolicyCacheOptions options)
    : client_(client), options_(std::move(options)) {}

std::shared_ptr<const CachedPolicy> PolicyCache::current() const {
  absl::MutexLock lock(&mu_);
  return current_;
}

int64_t PolicyCache::version() const {
  absl::MutexLock lock(&mu_);
  return current_ == nullptr ? 0 : current_->version;
}

int64_t PolicyCache::installs() const {
  absl::MutexLock lock(&mu_);
  return installs_;
}

absl::StatusOr<std::shared_ptr<const CachedPolicy>> PolicyCache::Decode(
    const v1::Policy& p) const {
  const std::string what = absl::StrCat("policy version ", p.version(), " of '", p.experiment(),
                                        "'");
  if (p.experiment() != options_.experiment) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": policy.experiment is '",
                                                   p.experiment(), "', expected '",
                                                   options_.experiment, "'"));
  }
  absl::StatusOr<GaussianPolicy> decoded = PolicyFromProto(p);
  if (!decoded.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": ", decoded.status().message()));
  }
  if (options_.expected_state_dim >= 0 && decoded->state_dim() != options_.expected_state_dim) {
    return absl::InvalidArgumentError(absl::StrCat(
        what, ": its feature map takes ", decoded->state_dim(),
        " observation dims (policy.feature_map.periodic), but this worker observes ",
        options_.expected_state_dim));
  }
  if (options_.expected_action_dim >= 0 &&
      decoded->action_dim() != options_.expected_action_dim) {
    return absl::InvalidArgumentError(absl::StrCat(
        what, ": it has ", decoded->action_dim(), " action dims (policy.action_dim), but this "
        "worker acts in ", options_.expected_action_dim));
  }
  auto cached = std::make_shared<CachedPolicy>(CachedPolicy{
      p.version(), p.iteration(), decoded->features().fingerprint(), p.exploratory(),
      *std::move(decoded)});
  return std::shared_ptr<const CachedPolicy>(std::move(cached));
}

absl::StatusOr<bool> PolicyCache::Refresh(const CallOptions& call) {
  if (absl::Status s = options_.Validate(); !s.ok()) return s;
  absl::MutexLock refresh(&refresh_mu_);
  v1::GetPolicyRequest req;
  req.set_experiment(options_.experiment);
  req.set_if_newer_than(version());
  req.set_worker_id(options_.worker_id);
  req.set_regenerates_feature_maps(true);
  absl::StatusOr<v1::GetPolicyResponse> resp = client_->GetPolicy(req, call);
  if (!resp.ok()) return resp.status();
  // No payload: the held version is the latest. A payload with a lower version means the
  // server's store was replaced; the server's latest wins.
  if (!resp->has_policy()) return false;
  absl::StatusOr<std::shared_ptr<const CachedPolicy>> decoded = Decode(resp->policy());
  if (!decoded.ok()) return decoded.status();
  absl::MutexLock lock(&mu_);
  current_ = *std::move(decoded);
  ++installs_;
  return true;
}

}  // namespace reps
