#include "client/rpc/rollout_uploader.h"

#include <algorithm>
#include <iterator>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "client/rpc/convert.h"

namespace reps {
namespace {

// Codes after which a batch is split and its roll-outs sent one by one: the server refused the
// batch for one roll-out's content (INVALID_ARGUMENT names its index) or its size.
bool SplitOn(absl::StatusCode code) {
  return code == absl::StatusCode::kInvalidArgument ||
         code == absl::StatusCode::kResourceExhausted;
}

}  // namespace

absl::Status RolloutUploaderOptions::Validate() const {
  if (experiment.empty()) return absl::InvalidArgumentError("uploader: experiment is empty");
  if (queue_capacity < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("uploader: queue_capacity = ", queue_capacity, ": must be >= 1"));
  }
  if (max_batch_rollouts < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("uploader: max_batch_rollouts = ", max_batch_rollouts, ": must be >= 1"));
  }
  if (max_batch_bytes < 1024) {
    return absl::InvalidArgumentError(
        absl::StrCat("uploader: max_batch_bytes = ", max_batch_bytes, ": must be >= 1024"));
  }
  if (linger < absl::ZeroDuration()) {
    return absl::InvalidArgumentError(
        absl::StrCat("uploader: linger = ", absl::FormatDuration(linger), ": must be >= 0"));
  }
  if (rpc_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "uploader: rpc_timeout = ", absl::FormatDuration(rpc_timeout), ": must be > 0"));
  }
  return absl::OkStatus();
}

RolloutUploader::RolloutUploader(LearnerClient* client, RolloutUploaderOptions options)
    : client_(client), options_(std::move(options)), options_status_(options_.Validate()) {
  if (options_status_.ok()) thread_ = std::thread([this] { Run(); });
}

RolloutUploader::~RolloutUploader() { Close(absl::ZeroDuration()); }

RolloutUploaderStats RolloutUploader::stats() const {
  absl::MutexLock lock(&mu_);
  RolloutUploaderStats s = stats_;
  s.queued = static_cast<int64_t>(queue_.size());
  return s;
}

absl::Status RolloutUploader::Enqueue(const Rollout& rollout, uint64_t feature_map_fingerprint,
                                      absl::Duration timeout) {
  if (!options_status_.ok()) return options_status_;
  if (rollout.id.empty()) {
    return absl::InvalidArgumentError(
        "rollout.id is empty: a roll-out needs a stable client-chosen id before it is uploaded");
  }
  v1::Rollout proto;
  RolloutToProto(rollout, feature_map_fingerprint, &proto);
  absl::MutexLock lock(&mu_);
  const auto room = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return closing_ || static_cast<int>(queue_.size()) < options_.queue_capacity;
  };
  mu_.AwaitWithTimeout(absl::Condition(&room), timeout);
  if (closing_) {
    return absl::FailedPreconditionError(
        absl::StrCat("uploader is closed: roll-out '", rollout.id, "' was not queued"));
  }
  if (!room()) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "upload queue full (", options_.queue_capacity, " roll-outs) for ",
        absl::FormatDuration(timeout), ": the learner at ", client_->address(),
        " is not keeping up or cannot be reached",
        stats_.last_error.empty() ? "" : absl::StrCat(" (last error: ", stats_.last_error, ")")));
  }
  queue_.push_back(std::move(proto));
  ++stats_.enqueued;
  return absl::OkStatus();
}

absl::Status RolloutUploader::Flush(absl::Duration timeout) {
  absl::MutexLock lock(&mu_);
  const int64_t interrupts = flush_interrupts_;
  const auto idle = [this, interrupts]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return aborted_ || flush_interrupts_ != interrupts ||
           (queue_.empty() && stats_.in_flight == 0);
  };
  const bool done = mu_.AwaitWithTimeout(absl::Condition(&idle), timeout);
  if (done && !aborted_ && flush_interrupts_ != interrupts &&
      !(queue_.empty() && stats_.in_flight == 0)) {
    return absl::CancelledError(absl::StrCat("uploader: flush interrupted with ",
                                             queue_.size() + stats_.in_flight,
                                             " roll-outs still unacknowledged"));
  }
  if (!done || aborted_) {
    return absl::DeadlineExceededError(absl::StrCat(
        "uploader: ", queue_.size() + stats_.in_flight, " roll-outs still unacknowledged after ",
        absl::FormatDuration(timeout),
        stats_.last_error.empty() ? "" : absl::StrCat(" (last error: ", stats_.last_error, ")")));
  }
  return absl::OkStatus();
}

void RolloutUploader::InterruptFlush() {
  absl::MutexLock lock(&mu_);
  ++flush_interrupts_;
}

int64_t RolloutUploader::Close(absl::Duration drain) {
  absl::MutexLock close(&close_mu_);
  {
    absl::MutexLock lock(&mu_);
    if (closed_) return stats_.unsent;
    closing_ = true;
    const auto idle = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
      return queue_.empty() && stats_.in_flight == 0;
    };
    mu_.AwaitWithTimeout(absl::Condition(&idle), drain);
    aborted_ = true;
  }
  cancel_.Cancel();  // ends a running attempt or backoff
  if (thread_.joinable()) thread_.join();
  absl::MutexLock lock(&mu_);
  stats_.unsent += static_cast<int64_t>(queue_.size());
  queue_.clear();
  closed_ = true;
  return stats_.unsent;
}

void RolloutUploader::Run() {
  for (;;) {
    std::vector<v1::Rollout> batch;
    {
      absl::MutexLock lock(&mu_);
      const auto work = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
        return aborted_ || closing_ || !queue_.empty();
      };
      // Bounded waits (the loop re-checks), so a lost wake-up can never park the thread.
      while (!mu_.AwaitWithTimeout(absl::Condition(&work), absl::Seconds(1))) {
      }
      if (aborted_) return;
      if (queue_.empty()) {
        if (closing_) return;
        continue;
      }
      if (options_.linger > absl::ZeroDuration() &&
          static_cast<int>(queue_.size()) < options_.max_batch_rollouts && !closing_) {
        const auto full = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
          return aborted_ || closing_ ||
                 static_cast<int>(queue_.size()) >= options_.max_batch_rollouts;
        };
        mu_.AwaitWithTimeout(absl::Condition(&full), options_.linger);
        if (aborted_) return;
      }
      int64_t bytes = 0;
      while (!queue_.empty() && static_cast<int>(batch.size()) < options_.max_batch_rollouts) {
        const int64_t size = static_cast<int64_t>(queue_.front().ByteSizeLong());
        if (!batch.empty() && bytes + size > options_.max_batch_bytes) break;
        bytes += size;
        batch.push_back(std::move(queue_.front()));
        queue_.pop_front();
      }
      stats_.in_flight = static_cast<int64_t>(batch.size());
    }
    SendBatch(std::move(batch));
    absl::MutexLock lock(&mu_);
    stats_.in_flight = 0;
    stats_.retrying = false;
    if (aborted_) return;
  }
}

void RolloutUploader::SendBatch(std::vector<v1::Rollout> batch) {
  absl::Status s = SubmitUntilDone(batch);
  if (s.ok()) return;
  if (s.code() == absl::StatusCode::kCancelled) {
    absl::MutexLock lock(&mu_);
    stats_.unsent += static_cast<int64_t>(batch.size());
    return;
  }
  if (batch.size() > 1 && SplitOn(s.code())) {
    for (size_t i = 0; i < batch.size(); ++i) {
      absl::Status one = SubmitUntilDone({batch[i]});
      if (one.code() == absl::StatusCode::kCancelled) {
        absl::MutexLock lock(&mu_);
        stats_.unsent += static_cast<int64_t>(batch.size() - i);
        return;
      }
      if (!one.ok()) {
        absl::MutexLock lock(&mu_);
        NoteRefusedLocked({&batch[i]}, one);
      }
      absl::MutexLock lock(&mu_);
      --stats_.in_flight;
    }
    return;
  }
  std::vector<const v1::Rollout*> all;
  all.reserve(batch.size());
  for (const v1::Rollout& r : batch) all.push_back(&r);
  absl::MutexLock lock(&mu_);
  NoteRefusedLocked(all, s);
}

void RolloutUploader::NoteRefusedLocked(const std::vector<const v1::Rollout*>& rollouts,
                                        const absl::Status& s) {
  stats_.refused += static_cast<int64_t>(rollouts.size());
  stats_.last_error = std::string(s.message());
  if (!options_.keep_refusals) return;
  for (const v1::Rollout* r : rollouts) {
    refusals_.push_back({r->id(), s});
    if (static_cast<int>(refusals_.size()) > kMaxKeptRefusals) {
      refusals_.pop_front();
      ++stats_.refusals_dropped;
    }
  }
}

std::vector<RolloutUploader::Refusal> RolloutUploader::TakeRefusals() {
  absl::MutexLock lock(&mu_);
  std::vector<Refusal> out(std::make_move_iterator(refusals_.begin()),
                           std::make_move_iterator(refusals_.end()));
  refusals_.clear();
  return out;
}

absl::Status RolloutUploader::SubmitUntilDone(const std::vector<v1::Rollout>& batch) {
  v1::SubmitRolloutsRequest req;
  req.set_experiment(options_.experiment);
  for (const v1::Rollout& r : batch) *req.add_rollouts() = r;
  CallOptions call;
  call.timeout = options_.rpc_timeout;
  call.cancel = &cancel_;
  for (int round = 1;; ++round) {
    absl::StatusOr<v1::SubmitRolloutsResponse> resp = client_->SubmitRollouts(req, call);
    if (resp.ok()) {
      absl::MutexLock lock(&mu_);
      stats_.accepted += resp->accepted();
      stats_.duplicates += resp->duplicate_ids_size();
      ++stats_.batches;
      stats_.retrying = false;
      // The last acknowledgement's, not the largest ever: after the server's store is replaced
      // its versions start again lower (before, the old store's stayed "latest" for good).
      stats_.latest_policy_version = resp->latest_policy_version();
      stats_.rollouts_until_update = resp->rollouts_until_update();
      return absl::OkStatus();
    }
    if (!IsRetryable(resp.status().code())) return resp.status();
    // Transient: the client already retried a few times; keep the same ids and wait a
    // backoff before the next round, without end (the server may be restarting).
    absl::Duration wait = client_->Backoff(std::min(round, 30));
    absl::MutexLock lock(&mu_);
    ++stats_.failed_rounds;
    stats_.retrying = true;
    stats_.last_error = std::string(resp.status().message());
    const auto aborted = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return aborted_; };
    if (mu_.AwaitWithTimeout(absl::Condition(&aborted), wait)) {
      return absl::CancelledError("uploader closed while retrying");
    }
  }
}

}  // namespace reps
