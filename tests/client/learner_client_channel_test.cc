// LearnerClient on a real channel to an in-process gRPC server: what its final errors say.
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "client/rpc/learner_client.h"
#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "reps/v1/learner_service.grpc.pb.h"

namespace reps {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

// A learner whose every GetStatus answers UNAVAILABLE itself, as reps-server does while it shuts
// down or when its store stays busy.
class BusyLearner final : public v1::Learner::Service {
  grpc::Status GetStatus(grpc::ServerContext*, const v1::GetStatusRequest*,
                         v1::GetStatusResponse*) override {
    return grpc::Status(grpc::StatusCode::UNAVAILABLE, "store: no read connection became free");
  }
};

// The server answered: its own reason is the error, not "cannot reach ... (is reps-server
// running there?)" or a TLS hint (before, any UNAVAILABLE got the unreachable text, and the
// TLS hint once the port was seen to listen).
TEST(LearnerClientChannelTest, AnUnavailableAnswerFromTheServerIsNotCalledUnreachable) {
  BusyLearner service;
  int port = 0;
  grpc::ServerBuilder builder;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(&service);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  ASSERT_NE(server, nullptr);
  ASSERT_GT(port, 0);
  LearnerClientOptions o;
  o.address = absl::StrCat("127.0.0.1:", port);
  o.retry.max_attempts = 2;
  o.retry.initial_backoff = absl::Milliseconds(1);
  absl::StatusOr<std::unique_ptr<LearnerClient>> client = LearnerClient::Connect(o);
  ASSERT_TRUE(client.ok()) << client.status();
  absl::StatusOr<v1::GetStatusResponse> r = (*client)->GetStatus(v1::GetStatusRequest());
  ASSERT_EQ(r.status().code(), absl::StatusCode::kUnavailable);
  const std::string message(r.status().message());
  EXPECT_THAT(message, HasSubstr(absl::StrCat("GetStatus: the learner at 127.0.0.1:", port,
                                              " is unavailable (2 attempts): store: no read "
                                              "connection became free")));
  EXPECT_THAT(message, Not(HasSubstr("cannot reach")));
  server->Shutdown();
}

}  // namespace
}  // namespace reps
