// The learning-curve CSV of reps-experiment: one header line, exactly
//   trial,iteration,rollouts,transitions,eval_mean_reward,eta,kl,ess,update_seconds
// then one row per trial x iteration (IterationRecord's first block; experiment.h). Numbers are
// written with enough digits to read back the same doubles (%.17g, update_seconds %.4f);
// eta, kl and ess are "nan" at iteration 0 and where the dual had no feasible solution.
// Stateless; thread-safe.
#ifndef REPS_SIM_EXPERIMENT_CSV_H_
#define REPS_SIM_EXPERIMENT_CSV_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "sim/experiment.h"

namespace reps {

inline constexpr char kExperimentCsvHeader[] =
    "trial,iteration,rollouts,transitions,eval_mean_reward,eta,kl,ess,update_seconds";

// One data line (no newline).
std::string ExperimentCsvRow(const IterationRecord& record);
// Header plus rows, each line ending in '\n'.
std::string ExperimentCsv(const std::vector<IterationRecord>& records);
// Writes ExperimentCsv() to `path` through a temporary file renamed into place (a reader never
// sees a half-written file, so it can be rewritten after every iteration). FailedPrecondition
// when it cannot be written (plot::WriteFileAtomically), naming the path.
absl::Status WriteExperimentCsv(const std::string& path,
                                const std::vector<IterationRecord>& records);
// Parses a CSV written by WriteExperimentCsv: the header must match exactly (after a UTF-8 byte
// order mark, if any; a repeat of it later, as in CSVs joined with cat, is skipped);
// InvalidArgument naming the line and column for a wrong field count, a malformed number or a
// negative count, and naming both lines for a (trial, iteration) that appears twice. Only the
// CSV's fields of the records are set. NotFound when the file cannot be opened.
absl::StatusOr<std::vector<IterationRecord>> ParseExperimentCsv(const std::string& text,
                                                                const std::string& source);
absl::StatusOr<std::vector<IterationRecord>> ReadExperimentCsv(const std::string& path);

}  // namespace reps

#endif  // REPS_SIM_EXPERIMENT_CSV_H_
