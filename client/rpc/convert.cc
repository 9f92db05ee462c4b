#include "client/rpc/convert.h"

#include <algorithm>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/runtime/status_macros.h"

namespace reps {
namespace {

absl::Status Invalid(std::string message) { return absl::InvalidArgumentError(std::move(message)); }

// The roll-out matrices travel row-major as float.
void AppendRowMajor(const Eigen::MatrixXd& m, google::protobuf::RepeatedField<float>* out) {
  out->Reserve(out->size() + static_cast<int>(m.size()));
  for (Eigen::Index t = 0; t < m.rows(); ++t) {
    for (Eigen::Index d = 0; d < m.cols(); ++d) out->Add(static_cast<float>(m(t, d)));
  }
}

// `rows` x `cols` from a row-major field the caller has checked holds rows * cols values.
Eigen::MatrixXd FromRowMajor(const google::protobuf::RepeatedField<float>& in, Eigen::Index rows,
                             Eigen::Index cols) {
  Eigen::MatrixXd m(rows, cols);
  int k = 0;
  for (Eigen::Index t = 0; t < rows; ++t) {
    for (Eigen::Index d = 0; d < cols; ++d) m(t, d) = in.Get(k++);
  }
  return m;
}

}  // namespace

std::vector<int> BandwidthGroupsOf(const v1::ObservationLayout& o) {
  std::vector<int> groups;
  groups.reserve(o.dim());
  if (o.bandwidth_group_size() > 0) {
    for (uint32_t g : o.bandwidth_group()) groups.push_back(static_cast<int>(g));
  } else if (o.group_sizes_size() > 0) {
    for (int g = 0; g < o.group_sizes_size(); ++g) groups.insert(groups.end(), o.group_sizes(g), g);
  } else {
    for (uint32_t d = 0; d < o.dim(); ++d) groups.push_back(static_cast<int>(d));
  }
  return groups;
}

std::string ObservationDimLabel(const v1::ObservationLayout& layout, int dim) {
  const std::string plain = absl::StrCat("observation[", dim, "]");
  const std::vector<int> groups = BandwidthGroupsOf(layout);
  if (dim < 0 || dim >= static_cast<int>(groups.size())) return plain;
  const int g = groups[dim];
  if (g < 0 || g >= layout.group_names_size() || layout.group_names(g).empty()) return plain;
  const std::string& name = layout.group_names(g);
  if (std::count(groups.begin(), groups.end(), g) == 1) return absl::StrCat(name, " (", plain, ")");
  return absl::StrCat(plain, " (", name, ")");
}

void ActionBoundsToProto(const ActionBounds& bounds, v1::ActionBounds* out) {
  out->Clear();
  for (Eigen::Index d = 0; d < bounds.low.size(); ++d) out->add_low(bounds.low(d));
  for (Eigen::Index d = 0; d < bounds.high.size(); ++d) out->add_high(bounds.high(d));
}

absl::StatusOr<ActionBounds> ActionBoundsFromProto(const v1::ActionBounds& in, const char* field) {
  ActionBounds b;
  b.low = Eigen::Map<const Eigen::VectorXd>(in.low().data(), in.low_size());
  b.high = Eigen::Map<const Eigen::VectorXd>(in.high().data(), in.high_size());
  RETURN_IF_ERROR(b.Validate(field));
  return b;
}

// The wire spec has no FeatureDraw: only the policy's map is sent, and it is always kIid
// (LearnerOptions). A kHaltonPaired map would be rebuilt as kIid by the receiver and refused
// there, because its fingerprint hashes the draw.
void FeatureMapSpecToProto(const FeatureMap& map, v1::FeatureMapSpec* out) {
  out->Clear();
  const FeatureMapSpec& spec = map.spec();
  for (bool p : spec.periodic) out->add_periodic(p);
  for (double b : spec.bandwidths) out->add_bandwidths(b);
  out->set_num_features(static_cast<uint32_t>(spec.num_features));
  out->set_seed(spec.seed);
  out->set_fingerprint(map.fingerprint());
}

absl::StatusOr<FeatureMap> FeatureMapFromProto(const v1::FeatureMapSpec& in) {
  if (in.bandwidths_size() != in.periodic_size()) {
    return Invalid(absl::StrCat("feature_map.bandwidths has ", in.bandwidths_size(),
                                " entries; expected one per input dim (", in.periodic_size(),
                                ", the size of feature_map.periodic)"));
  }
  FeatureMapSpec spec;
  spec.periodic.assign(in.periodic().begin(), in.periodic().end());
  spec.bandwidths.assign(in.bandwidths().begin(), in.bandwidths().end());
  spec.num_features = static_cast<int>(in.num_features());
  spec.seed = in.seed();
  absl::StatusOr<FeatureMap> map = FeatureMap::Create(std::move(spec));
  if (!map.ok()) return Invalid(absl::StrCat("feature_map: ", map.status().message()));
  if (map->fingerprint() != in.fingerprint()) {
    return Invalid(absl::StrCat("feature_map.fingerprint is ", in.fingerprint(),
                                " but the map regenerated from the spec has ", map->fingerprint(),
                                "; the sender uses another feature-map generator"));
  }
  return map;
}

void FeatureMatricesToProto(const FeatureMap& map, v1::FeatureMatrices* out) {
  out->Clear();
  const Eigen::MatrixXd& omega = map.omega();
  out->set_fingerprint(map.fingerprint());
  out->set_rows(static_cast<uint32_t>(omega.rows()));
  out->set_cols(static_cast<uint32_t>(omega.cols()));
  out->mutable_omega()->Reserve(static_cast<int>(omega.size()));
  for (Eigen::Index l = 0; l < omega.rows(); ++l) {
    for (Eigen::Index j = 0; j < omega.cols(); ++j) out->add_omega(omega(l, j));
  }
  const Eigen::VectorXd& phase = map.phase();
  out->mutable_phase()->Reserve(static_cast<int>(phase.size()));
  for (Eigen::Index l = 0; l < phase.size(); ++l) out->add_phase(phase(l));
}

absl::Status CheckFeatureMatrices(const FeatureMap& map, const v1::FeatureMatrices& m) {
  const Eigen::MatrixXd& omega = map.omega();
  if (m.fingerprint() != map.fingerprint()) {
    return Invalid(absl::StrCat("feature_matrices.fingerprint is ", m.fingerprint(),
                                "; expected the policy's feature map ", map.fingerprint()));
  }
  if (m.rows() != omega.rows() || m.cols() != omega.cols() ||
      m.omega_size() != static_cast<int>(omega.size()) ||
      m.phase_size() != static_cast<int>(map.phase().size())) {
    return Invalid(absl::StrCat("feature_matrices: expected omega ", omega.rows(), " x ",
                                omega.cols(), " and ", map.phase().size(), " phases, got ",
                                m.rows(), " x ", m.cols(), " (", m.omega_size(), " values) and ",
                                m.phase_size(), " phases"));
  }
  int k = 0;
  for (Eigen::Index l = 0; l < omega.rows(); ++l) {
    for (Eigen::Index j = 0; j < omega.cols(); ++j, ++k) {
      if (m.omega(k) != omega(l, j)) {
        return Invalid(absl::StrCat("feature_matrices.omega[", l, "][", j, "] is ", m.omega(k),
                                    " but the regenerated map has ", omega(l, j)));
      }
    }
  }
  for (int l = 0; l < m.phase_size(); ++l) {
    if (m.phase(l) != map.phase()(l)) {
      return Invalid(absl::StrCat("feature_matrices.phase[", l, "] is ", m.phase(l),
                                  " but the regenerated map has ", map.phase()(l)));
    }
  }
  return absl::OkStatus();
}

void PolicyToProto(const GaussianPolicy& policy, const PolicyHeader& header,
                   bool include_feature_matrices, v1::Policy* out) {
  out->Clear();
  out->set_experiment(header.experiment);
  out->set_version(header.version);
  out->set_iteration(header.iteration);
  out->set_created_unix_ms(header.created_unix_ms);
  FeatureMapSpecToProto(policy.features(), out->mutable_feature_map());
  if (include_feature_matrices) {
    FeatureMatricesToProto(policy.features(), out->mutable_feature_matrices());
  }
  const Eigen::MatrixXd& w = policy.mean_weights();
  out->set_action_dim(static_cast<uint32_t>(policy.action_dim()));
  out->mutable_mean_weights()->Reserve(static_cast<int>(w.size()));
  for (Eigen::Index l = 0; l < w.rows(); ++l) {
    for (Eigen::Index a = 0; a < w.cols(); ++a) out->add_mean_weights(w(l, a));
  }
  const Eigen::MatrixXd& f = policy.covariance_factor();
  out->mutable_covariance_factor()->Reserve(static_cast<int>(PackedTriangleSize(f.rows())));
  for (Eigen::Index i = 0; i < f.rows(); ++i) {
    for (Eigen::Index j = 0; j <= i; ++j) out->add_covariance_factor(f(i, j));
  }
  out->set_noise_variance(policy.noise_variance());
  ActionBoundsToProto(policy.bounds(), out->mutable_bounds());
  out->set_exploratory(policy.is_exploratory());
}

absl::StatusOr<GaussianPolicy> PolicyFromProto(const v1::Policy& in) {
  ASSIGN_OR_RETURN(FeatureMap map, FeatureMapFromProto(in.feature_map()));
  if (in.has_feature_matrices()) RETURN_IF_ERROR(CheckFeatureMatrices(map, in.feature_matrices()));
  ASSIGN_OR_RETURN(ActionBounds bounds, ActionBoundsFromProto(in.bounds(), "policy.bounds"));
  const int64_t l = map.num_features();
  const int64_t a = bounds.dim();
  if (in.action_dim() != a) {
    return Invalid(absl::StrCat("policy.action_dim is ", in.action_dim(), " but policy.bounds has ",
                                a, " dims"));
  }
  if (in.mean_weights_size() != l * a) {
    return Invalid(absl::StrCat("policy.mean_weights has ", in.mean_weights_size(),
                                " values; expected ", l * a, " (", l, " features x ", a,
                                " action dims, row-major)"));
  }
  if (in.covariance_factor_size() != PackedTriangleSize(l)) {
    return Invalid(absl::StrCat("policy.covariance_factor has ", in.covariance_factor_size(),
                                " values; expected ", PackedTriangleSize(l),
                                " (the packed lower triangle of ", l, " x ", l, ")"));
  }
  Eigen::MatrixXd w(l, a);
  int k = 0;
  for (int64_t i = 0; i < l; ++i) {
    for (int64_t j = 0; j < a; ++j) w(i, j) = in.mean_weights(k++);
  }
  Eigen::MatrixXd f = Eigen::MatrixXd::Zero(l, l);
  k = 0;
  for (int64_t i = 0; i < l; ++i) {
    for (int64_t j = 0; j <= i; ++j) f(i, j) = in.covariance_factor(k++);
  }
  absl::StatusOr<GaussianPolicy> policy =
      GaussianPolicy::Create(std::move(map), std::move(w), std::move(f), in.noise_variance(),
                             std::move(bounds));
  if (!policy.ok()) return Invalid(absl::StrCat("policy: ", policy.status().message()));
  return policy;
}

void RolloutToProto(const Rollout& r, uint64_t feature_map_fingerprint, v1::Rollout* out) {
  out->Clear();
  out->set_id(r.id);
  out->set_worker_id(r.worker_id);
  out->set_policy_version(r.policy_version);
  out->set_feature_map_fingerprint(feature_map_fingerprint);
  AppendRowMajor(r.observations, out->mutable_observations());
  AppendRowMajor(r.actions, out->mutable_actions());
  AppendRowMajor(r.raw_actions, out->mutable_raw_actions());
  out->mutable_rewards()->Reserve(static_cast<int>(r.rewards.size()));
  for (Eigen::Index t = 0; t < r.rewards.size(); ++t) out->add_rewards(r.rewards(t));
  for (uint8_t c : r.clipped) out->add_clipped(c != 0);
  out->set_ended_by_reset(r.ended_by_reset);
  out->set_finished_unix_ms(r.finished_unix_ms);
  for (const std::string& n : r.measurement_names) out->add_measurement_names(n);
  AppendRowMajor(r.measurements, out->mutable_measurements());
}

absl::StatusOr<Rollout> RolloutFromProto(const v1::Rollout& in, int observation_dim,
                                         int action_dim) {
  const int64_t t = in.rewards_size();
  if (t < 1) {
    return Invalid(absl::StrCat("rollout '", in.id(),
                                "': rewards is empty; a roll-out needs at least one step"));
  }
  if (in.observations_size() != (t + 1) * observation_dim) {
    return Invalid(absl::StrCat("rollout '", in.id(), "': observations has ",
                                in.observations_size(), " values; expected ",
                                (t + 1) * observation_dim, " = (", t, " steps + 1) x ",
                                observation_dim, " observation dims, row-major"));
  }
  if (in.actions_size() != t * action_dim) {
    return Invalid(absl::StrCat("rollout '", in.id(), "': actions has ", in.actions_size(),
                                " values; expected ", t * action_dim, " = ", t, " steps x ",
                                action_dim, " action dims, row-major"));
  }
  if (in.raw_actions_size() != 0 && in.raw_actions_size() != t * action_dim) {
    return Invalid(absl::StrCat("rollout '", in.id(), "': raw_actions has ",
                                in.raw_actions_size(), " values; expected 0 or ", t * action_dim,
                                " = ", t, " steps x ", action_dim, " action dims, row-major"));
  }
  if (in.clipped_size() != 0 && in.clipped_size() != t) {
    return Invalid(absl::StrCat("rollout '", in.id(), "': clipped has ", in.clipped_size(),
                                " values; expected 0 or ", t, " (one per step)"));
  }
  Rollout r;
  r.id = in.id();
  r.worker_id = in.worker_id();
  r.policy_version = in.policy_version();
  r.feature_map_fingerprint = in.feature_map_fingerprint();
  r.ended_by_reset = in.ended_by_reset();
  r.finished_unix_ms = in.finished_unix_ms();
  r.observations = FromRowMajor(in.observations(), t + 1, observation_dim);
  r.actions = FromRowMajor(in.actions(), t, action_dim);
  if (in.raw_actions_size() != 0) r.raw_actions = FromRowMajor(in.raw_actions(), t, action_dim);
  r.rewards = Eigen::Map<const Eigen::VectorXd>(in.rewards().data(), t);
  r.clipped.assign(in.clipped().begin(), in.clipped().end());
  const int names = in.measurement_names_size();
  if (in.measurements_size() != t * names) {
    return Invalid(absl::StrCat("rollout '", in.id(), "': measurements has ",
                                in.measurements_size(), " values; expected ", t * names, " = ", t,
                                " steps x ", names, " measurement_names, row-major"));
  }
  r.measurement_names.assign(in.measurement_names().begin(), in.measurement_names().end());
  r.measurements = FromRowMajor(in.measurements(), names > 0 ? t : 0, names);
  if (absl::Status s = r.ValidateMeasurements(); !s.ok()) return Invalid(std::string(s.message()));
  return r;
}

}  // namespace reps
