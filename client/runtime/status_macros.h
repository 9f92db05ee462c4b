// Status propagation helpers used across the project.
// The installed Abseil has no status_macros.h, so the project defines these once here.
// RETURN_IF_ERROR(expr): returns the absl::Status of `expr` if it is not OK.
// ASSIGN_OR_RETURN(lhs, expr): evaluates an absl::StatusOr, returns its status on error,
// otherwise moves the value into `lhs` (which may be a declaration, e.g. `auto x`).
#ifndef REPS_CLIENT_RUNTIME_STATUS_MACROS_H_
#define REPS_CLIENT_RUNTIME_STATUS_MACROS_H_

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#define REPS_STATUS_CONCAT_INNER_(a, b) a##b
#define REPS_STATUS_CONCAT_(a, b) REPS_STATUS_CONCAT_INNER_(a, b)

#define RETURN_IF_ERROR(expr)                      \
  do {                                             \
    ::absl::Status reps_status_ = (expr);          \
    if (!reps_status_.ok()) return reps_status_;   \
  } while (false)

#define REPS_ASSIGN_OR_RETURN_IMPL_(tmp, lhs, expr) \
  auto tmp = (expr);                                \
  if (!tmp.ok()) return tmp.status();               \
  lhs = std::move(tmp).value()

#define ASSIGN_OR_RETURN(lhs, expr) \
  REPS_ASSIGN_OR_RETURN_IMPL_(REPS_STATUS_CONCAT_(reps_statusor_, __LINE__), lhs, expr)

#endif  // REPS_CLIENT_RUNTIME_STATUS_MACROS_H_
