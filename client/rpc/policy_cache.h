// PolicyCache: a worker's copy of an experiment's latest policy, refreshed between roll-outs.
// Refresh() asks GetPolicy with if_newer_than = the held version and regenerates_feature_maps
// set, so an unchanged version costs one small round trip and a new one arrives without its
// frequency matrix; the GaussianPolicy is rebuilt with the feature map regenerated from its
// spec and the fingerprint checked (convert.h: PolicyFromProto). A policy that does not decode,
// belongs to another experiment, or does not fit the expected layout is refused and the held
// one is kept.
//
// Thread safety: all methods may be called concurrently; Refresh() calls are serialised by
// refresh_mu_ (one RPC at a time), current() only takes mu_ briefly. The returned policies are
// immutable and stay valid while the caller holds the shared_ptr. The LearnerClient is not
// owned and must outlive the cache.
#ifndef REPS_CLIENT_RPC_POLICY_CACHE_H_
#define REPS_CLIENT_RPC_POLICY_CACHE_H_

#include <cstdint>
#include <memory>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "client/rpc/learner_client.h"
#include "client/runtime/gaussian_policy.h"

namespace reps {

struct PolicyCacheOptions {
  // The experiment's name. Required.
  std::string experiment;
  // Reported to the server (GetStatus shows each worker's policy lag); may be empty.
  std::string worker_id;
  // When >= 0, a policy with another state / action dimension is refused (the worker's
  // environment must match the experiment). -1: not checked.
  int expected_state_dim = -1;
  int expected_action_dim = -1;

  absl::Status Validate() const;
};

// One decoded policy version.
struct CachedPolicy {
  int64_t version = 0;
  int64_t iteration = 0;
  uint64_t fingerprint = 0;  // of the policy's feature map
  bool exploratory = false;
  GaussianPolicy policy;
};

class PolicyCache {
 public:
  PolicyCache(LearnerClient* client, PolicyCacheOptions options);

  // Fetches and installs a newer version if the server has one. Returns true when the held
  // policy changed, false when it is current. Errors: the client's (unreachable server, ...),
  // or InvalidArgument for a policy that does not decode or fit (the message names the version
  // and the field); the held policy is kept in every error case. `call` is passed to the RPC
  // (workers use unlimited attempts and a Canceller).
  absl::StatusOr<bool> Refresh(const CallOptions& call = {});

  // The held policy; null before the first successful Refresh().
  std::shared_ptr<const CachedPolicy> current() const;
  // Its version; 0 before the first successful Refresh().
  int64_t version() const;
  // Policies installed so far (Refresh() calls that returned true).
  int64_t installs() const;

  const PolicyCacheOptions& options() const { return options_; }

 private:
  absl::StatusOr<std::shared_ptr<const CachedPolicy>> Decode(const v1::Policy& policy) const;

  LearnerClient* const client_;
  const PolicyCacheOptions options_;
  absl::Mutex refresh_mu_;  // serialises Refresh(); taken before mu_
  mutable absl::Mutex mu_;
  std::shared_ptr<const CachedPolicy> current_ ABSL_GUARDED_BY(mu_);
  int64_t installs_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace reps

#endif  // REPS_CLIENT_RPC_POLICY_CACHE_H_
