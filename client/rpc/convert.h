// Conversions between the wire messages (reps.v1, proto/) and the policy runtime's types
// (client/runtime): roll-outs, action bounds, feature maps and Gaussian policies. Used by the
// workers (client library) and by the server, so both sides agree on the layout: matrices are
// row-major; observations and actions travel as float (the learner sees them rounded to float);
// the covariance factor travels as its packed lower triangle, row by row.
// A received policy's feature map is regenerated from its FeatureMapSpec with the specified
// generator and must reproduce the shipped fingerprint. Pure functions; thread-safe.
#ifndef REPS_CLIENT_RPC_CONVERT_H_
#define REPS_CLIENT_RPC_CONVERT_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/runtime/feature_map.h"
#include "client/runtime/gaussian_policy.h"
#include "client/runtime/policy.h"
#include "client/runtime/rollout.h"
#include "reps/v1/experiment.pb.h"
#include "reps/v1/policy.pb.h"
#include "reps/v1/rollout.pb.h"

namespace reps {

// --- Observation layout ---
// Per observation dim its bandwidth group id (ObservationLayout: bandwidth_group, or group_sizes
// as runs of dims, or with neither one group per dim). The layout is assumed valid (the server
// checks it at creation: ValidateExperimentConfig).
std::vector<int> BandwidthGroupsOf(const v1::ObservationLayout& layout);
// A person's name for observation dim `dim`: "theta (observation[0])" when the dim is alone in a
// group with a name (group_names), "observation[17] (image)" in a named group of several dims,
// "observation[3]" otherwise.
std::string ObservationDimLabel(const v1::ObservationLayout& layout, int dim);

// --- Action bounds ---
void ActionBoundsToProto(const ActionBounds& bounds, v1::ActionBounds* out);
// Checks counts and finiteness (ActionBounds::Validate); `field` prefixes the message.
absl::StatusOr<ActionBounds> ActionBoundsFromProto(const v1::ActionBounds& in, const char* field);

// --- Feature maps ---
// The spec and the map's fingerprint.
void FeatureMapSpecToProto(const FeatureMap& map, v1::FeatureMapSpec* out);
// Regenerates the map from the spec; FailedPrecondition-free: InvalidArgument if the spec is
// invalid or its fingerprint does not match the regenerated map's (another generator or a
// corrupted message).
absl::StatusOr<FeatureMap> FeatureMapFromProto(const v1::FeatureMapSpec& spec);
// Omega (unscaled) and the phases, row-major.
void FeatureMatricesToProto(const FeatureMap& map, v1::FeatureMatrices* out);
// Checks that shipped matrices are bit-identical to the map's own draws.
absl::Status CheckFeatureMatrices(const FeatureMap& map, const v1::FeatureMatrices& matrices);

// --- Policies ---
struct PolicyHeader {
  std::string experiment;
  int64_t version = 0;
  int64_t iteration = 0;
  int64_t created_unix_ms = 0;
};
// Writes the whole policy; the feature matrices only if include_feature_matrices.
void PolicyToProto(const GaussianPolicy& policy, const PolicyHeader& header,
                   bool include_feature_matrices, v1::Policy* out);
// Rebuilds the policy: regenerates the feature map (fingerprint checked), unpacks the factor,
// validates every shape (GaussianPolicy::Create). If feature_matrices are present they must equal
// the regenerated ones.
absl::StatusOr<GaussianPolicy> PolicyFromProto(const v1::Policy& in);
// Number of doubles in a packed lower triangle of an L x L matrix.
inline int64_t PackedTriangleSize(int64_t l) { return l * (l + 1) / 2; }

// --- Roll-outs ---
// `feature_map_fingerprint` is the fingerprint of the policy that produced the roll-out (0: do
// not claim one).
void RolloutToProto(const Rollout& rollout, uint64_t feature_map_fingerprint, v1::Rollout* out);
// Reshapes the packed fields for the given dims: T = rewards size, observations must hold
// (T + 1) x observation_dim values, actions T x action_dim, clipped T or none. Errors name the
// field and the expected count. Does not check finiteness or the length cap: call
// Rollout::Validate on the result.
absl::StatusOr<Rollout> RolloutFromProto(const v1::Rollout& in, int observation_dim,
                                         int action_dim);

}  // namespace reps

#endif  // REPS_CLIENT_RPC_CONVERT_H_
