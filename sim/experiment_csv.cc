#include "sim/experiment_csv.h"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "client/plot/canvas.h"

namespace reps {
namespace {

std::string Number(double v) {
  if (std::isnan(v)) return "nan";
  return absl::StrFormat("%.17g", v);
}

absl::Status BadField(const std::string& source, int line, const char* column,
                      absl::string_view value) {
  return absl::InvalidArgumentError(absl::StrCat(source, ":", line, ": column ", column, ": '",
                                                 value, "' is not a valid number"));
}

bool ParseDouble(absl::string_view s, double* out) {
  if (s == "nan") {
    *out = std::numeric_limits<double>::quiet_NaN();
    return true;
  }
  return absl::SimpleAtod(s, out);
}

}  // namespace

std::string ExperimentCsvRow(const IterationRecord& r) {
  return absl::StrCat(r.trial, ",", r.iteration, ",", r.rollouts, ",", r.transitions, ",",
                      Number(r.eval_mean_reward), ",", Number(r.eta), ",", Number(r.kl), ",",
                      Number(r.ess), ",", absl::StrFormat("%.4f", r.update_seconds));
}

std::string ExperimentCsv(const std::vector<IterationRecord>& records) {
  std::string out = absl::StrCat(kExperimentCsvHeader, "\n");
  for (const IterationRecord& r : records) absl::StrAppend(&out, ExperimentCsvRow(r), "\n");
  return out;
}

absl::Status WriteExperimentCsv(const std::string& path,
                                const std::vector<IterationRecord>& records) {
  return plot::WriteFileAtomically(path, ExperimentCsv(records));
}

absl::StatusOr<std::vector<IterationRecord>> ParseExperimentCsv(const std::string& text,
                                                                const std::string& source) {
  std::vector<IterationRecord> records;
  std::istringstream in(text);
  std::string line;
  int number = 0;
  bool header = false;
  static const char* kColumns[] = {
      "trial", "iteration", "rollouts", "transitions",   "eval_mean_reward",
      "eta",   "kl",        "ess",      "update_seconds"};
  // Where each (trial, iteration) was read: a row that repeats one is refused (before, it
  // counted as one more trial and narrowed the error band).
  std::map<std::pair<int, int>, int> seen;
  while (std::getline(in, line)) {
    ++number;
    absl::string_view view = absl::StripTrailingAsciiWhitespace(line);  // tolerates CRLF
    absl::ConsumePrefix(&view, "\xEF\xBB\xBF");  // a UTF-8 byte order mark (of each file joined)
    if (header && view == kExperimentCsvHeader) continue;  // files joined with cat
    if (!header) {
      if (view != kExperimentCsvHeader) {
        return absl::InvalidArgumentError(absl::StrCat(source, ":1: header is '", view,
                                                       "', expected '", kExperimentCsvHeader, "'"));
      }
      header = true;
      continue;
    }
    if (view.empty()) continue;
    const std::vector<absl::string_view> f = absl::StrSplit(view, ',');
    if (f.size() != 9) {
      return absl::InvalidArgumentError(
          absl::StrCat(source, ":", number, ": ", f.size(), " fields, expected 9"));
    }
    IterationRecord r;
    int* ints[] = {&r.trial, &r.iteration, &r.rollouts, &r.transitions};
    for (int c = 0; c < 4; ++c) {
      if (!absl::SimpleAtoi(f[c], ints[c])) return BadField(source, number, kColumns[c], f[c]);
      if (*ints[c] < 0) {
        return absl::InvalidArgumentError(absl::StrCat(source, ":", number, ": column ",
                                                       kColumns[c], ": ", *ints[c],
                                                       " is negative"));
      }
    }
    const auto [where, fresh] = seen.emplace(std::make_pair(r.trial, r.iteration), number);
    if (!fresh) {
      return absl::InvalidArgumentError(absl::StrCat(
          source, ":", number, ": trial ", r.trial, ", iteration ", r.iteration,
          " is already on line ", where->second,
          " (a run writes each once; to join the CSVs of reruns, leave out the rows they repeat)"));
    }
    double* doubles[] = {&r.eval_mean_reward, &r.eta, &r.kl, &r.ess, &r.update_seconds};
    for (int c = 4; c < 9; ++c) {
      if (!ParseDouble(f[c], doubles[c - 4])) return BadField(source, number, kColumns[c], f[c]);
    }
    if (!std::isfinite(r.eval_mean_reward)) {
      return BadField(source, number, "eval_mean_reward", f[4]);
    }
    r.policy_updated = !std::isnan(r.eta);
    records.push_back(r);
  }
  if (!header) {
    return absl::InvalidArgumentError(
        absl::StrCat(source, ": empty file, expected the header '", kExperimentCsvHeader, "'"));
  }
  return records;
}

absl::StatusOr<std::vector<IterationRecord>> ReadExperimentCsv(const std::string& path) {
  std::ifstream in(path);
  if (!in) {
    return absl::NotFoundError(
        absl::StrCat("cannot open '", path, "' for reading: ", std::strerror(errno)));
  }
  std::stringstream buffer;
  buffer << in.rdbuf();
  return ParseExperimentCsv(buffer.str(), path);
}

}  // namespace reps
