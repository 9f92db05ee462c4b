// Experiment configs (reps.v1.ExperimentConfig): the documented defaults, validation, text-format
// loading and the mapping to the learner's options. Validation names the offending field with
// its path (e.g. "observation.periodic_dims[1]") and value. Pure functions; thread-safe.
#ifndef REPS_SERVER_SERVICE_EXPERIMENT_CONFIG_H_
#define REPS_SERVER_SERVICE_EXPERIMENT_CONFIG_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/rpc/experiment_name.h"  // ValidateExperimentName, the names' rule
#include "client/runtime/policy.h"
#include "reps/v1/experiment.pb.h"
#include "server/learner/learner.h"

namespace reps {

// Defaults for fields left at zero (see experiment.proto). search_sweeps, value_cv_folds,
// pca.min_ratio and value_basis_ratio take the learner's own defaults (LearnerOptions).
inline constexpr int kDefaultNumFeatures = 500;
inline constexpr int kDefaultWindowRollouts = 30;
inline constexpr int kDefaultRolloutsPerUpdate = 10;
inline constexpr int kDefaultInitialRollouts = 30;
inline constexpr int kDefaultMaxRolloutSteps = 2000;
// Upper limits that keep one experiment from exhausting the server.
inline constexpr int kMaxObservationDim = 65536;
inline constexpr int kMaxActionDim = 64;
inline constexpr int kMaxNumFeatures = 5000;
inline constexpr int kMaxWindowRollouts = 10000;
inline constexpr int kMaxRolloutStepsLimit = 1000000;

// The config with every zero / unset field replaced by its default (method, counts,
// optimise flags). Fields without a default are left as they are.
v1::ExperimentConfig WithDefaults(v1::ExperimentConfig config);

// Checks every field of `config` (defaults applied first, so zeros are fine where a default
// exists). InvalidArgument names the field, the value and what is expected.
absl::Status ValidateExperimentConfig(const v1::ExperimentConfig& config);

// WithDefaults + Validate: what the server stores.
absl::StatusOr<v1::ExperimentConfig> NormalizeExperimentConfig(v1::ExperimentConfig config);

// Parses text format; errors carry `source` (a file name) with line and column.
absl::StatusOr<v1::ExperimentConfig> ParseExperimentConfigText(const std::string& text,
                                                               const std::string& source);
// Reads and parses a text-format file (not validated; call NormalizeExperimentConfig).
absl::StatusOr<v1::ExperimentConfig> LoadExperimentConfigFile(const std::string& path);

// Per observation dim, its bandwidth group id (0..G-1), from bandwidth_group or group_sizes,
// or 0..dim-1 when neither is given. Assumes a valid config.
std::vector<int> BandwidthGroups(const v1::ExperimentConfig& config);
int NumBandwidthGroups(const v1::ExperimentConfig& config);
// Per observation dim, whether it is periodic. Assumes a valid config.
std::vector<bool> PeriodicDims(const v1::ExperimentConfig& config);
// The action bounds as the runtime holds them. Assumes a valid config.
ActionBounds ConfigActionBounds(const v1::ExperimentConfig& config);

// The learner's options for a valid config (validates it first). Only the header of the learner
// is needed; LearnerOptions::Validate is left to Learner::Create.
absl::StatusOr<LearnerOptions> ToLearnerOptions(const v1::ExperimentConfig& config);

}  // namespace reps

#endif  // REPS_SERVER_SERVICE_EXPERIMENT_CONFIG_H_
