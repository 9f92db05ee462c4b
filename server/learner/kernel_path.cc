// The exact-kernel path (Sec. 2.2-2.5): V is a kernel expansion over every sampled state
// (Eq. 8 with S~ = all observations), the embedding is kernel ridge regression with the product
// kernel k_s k_a (Eq. 9-10), and the policy is the weighted GP of Eq. 16-17. O(n^3): the
// reference implementation and the small-n path.
#include <cmath>
#include <limits>
#include <utility>

#include "Eigen/Cholesky"
#include "client/runtime/status_macros.h"
#include "server/learner/embedding.h"
#include "server/learner/kernels.h"
#include "server/learner/linalg.h"
#include "server/learner/paths.h"
#include "server/learner/policy_fit.h"

namespace reps {
namespace {

class KernelPath : public LearnerPath {
 public:
  explicit KernelPath(PathSettings s) : LearnerPath(std::move(s)) {}

  absl::StatusOr<Design> BuildDesign(const TransitionData& data,
                                     const HyperParameters& h) const override {
    const KernelSpec ks = StateKernel(h);
    const Eigen::MatrixXd k_all = GaussianGram(ks, data.all_states, data.all_states);  // M x M
    // Kernel PCA of the V basis (LearnerOptions::value_basis_ratio): with the centred Gram
    // H K H = U L U^T, the j-th component of a state is y_j(s) = k(s, S~) (H U L^{-1/2})_j, so
    // V = sum_j beta_j y_j is the RKHS function with coefficients H U L^{-1/2} beta.
    Eigen::MatrixXd centred = k_all;
    centred.rowwise() -= k_all.colwise().mean();
    centred.colwise() -= centred.rowwise().mean();
    const RangeEigen re = RangeEigenDecomposition(centred, settings_.value_basis_ratio,
                                                   settings_.value_basis_components);
    Eigen::MatrixXd coef = re.vectors * re.eigenvalues.cwiseSqrt().cwiseInverse().asDiagonal();
    coef.rowwise() -= coef.colwise().mean();  // H U L^{-1/2}
    const Eigen::MatrixXd y_all = k_all * coef;  // M x k
    const Eigen::MatrixXd y_s = TransitionData::Rows(y_all, data.state_row);
    Eigen::MatrixXd y_next = TransitionData::Rows(y_all, data.next_row);
    Design d;
    d.initial_mean = TransitionData::Rows(y_all, data.initial_row).colwise().mean().transpose();
    d.basis = [ks, centres = data.all_states, coef](const Eigen::MatrixXd& states)
        -> Eigen::MatrixXd { return GaussianGram(ks, states, centres) * coef; };
    if (settings_.transition_model == TransitionModel::kSamples) {
      // E[y(s') | s_i, a_i] = y(s'_i): no embedding, no predict_next.
      d.design = BellmanDesign(y_s, y_next, d.initial_mean, settings_.gamma);
      return d;
    }
    const Eigen::MatrixXd k_sa = StateActionGram(data, h, k_all);
    ASSIGN_OR_RETURN(KernelEmbedding emb, KernelEmbedding::Fit(k_sa, h.embedding_regularizer));
    d.design = BellmanDesign(y_s, emb.Predict(k_sa, y_next), d.initial_mean, settings_.gamma);
    d.predict_next = [ke = EmbeddingStateKernel(h), ka = ActionKernel(h), train_states = data.states,
                      train_actions = data.actions, emb = std::move(emb),
                      y_next = std::move(y_next)](
                         const Eigen::MatrixXd& states,
                         const Eigen::MatrixXd& actions) -> Eigen::MatrixXd {
      const Eigen::MatrixXd cross = GaussianGram(ke, train_states, states)
                                        .cwiseProduct(GaussianGram(ka, train_actions, actions));
      return emb.Predict(cross, y_next);
    };
    return d;
  }

  absl::StatusOr<FittedPolicy> FitPolicy(const TransitionData& data,
                                         const Eigen::VectorXd& weights,
                                         const HyperParameters& h) const override {
    ASSIGN_OR_RETURN(KernelPolicy policy,
                     KernelPolicy::Fit(PolicyKernel(h), data.states, data.policy_actions, weights,
                                       h.policy_noise_variance, settings_.bounds));
    FittedPolicy out;
    out.policy = std::make_shared<KernelPolicy>(std::move(policy));
    return out;
  }

  double EmbeddingCvError(const TransitionData& data, const HyperParameters& h,
                          CvCache* /*cache*/) const override {
    // Sec. 2.6: sum_i sum_j (k(s~_j, s'_i) - sum_l beta_l(s_i, a_i) k(s~_j, s'_l))^2 over
    // held-out transitions i and all window states s~_j.
    const KernelSpec ks = StateKernel(h);
    const Eigen::MatrixXd k_all = GaussianGram(ks, data.all_states, data.all_states);
    const Eigen::MatrixXd y_next = TransitionData::Rows(k_all, data.next_row);
    const Eigen::MatrixXd k_sa = StateActionGram(data, h, k_all);
    const std::vector<std::vector<int>> folds = TwoFolds(data.num_rollouts);
    std::vector<int> fold_of(data.num_rollouts);
    for (int f = 0; f < 2; ++f) {
      for (int k : folds[f]) fold_of[k] = f;
    }
    double total = 0.0;
    for (int f = 0; f < 2; ++f) {
      std::vector<int> train, test;
      for (int i = 0; i < data.size(); ++i) (fold_of[data.rollout[i]] == f ? test : train).push_back(i);
      Eigen::MatrixXd k_train(train.size(), train.size()), k_cross(train.size(), test.size());
      for (std::size_t a = 0; a < train.size(); ++a) {
        for (std::size_t b = 0; b < train.size(); ++b) k_train(a, b) = k_sa(train[a], train[b]);
        for (std::size_t b = 0; b < test.size(); ++b) k_cross(a, b) = k_sa(train[a], test[b]);
      }
      absl::StatusOr<KernelEmbedding> emb = KernelEmbedding::Fit(k_train, h.embedding_regularizer);
      if (!emb.ok()) return std::numeric_limits<double>::infinity();
      const Eigen::MatrixXd pred = emb->Predict(k_cross, TransitionData::Rows(y_next, train));
      total += (TransitionData::Rows(y_next, test) - pred).squaredNorm();
    }
    return total / data.size();
  }

  double PolicyCvLoss(const TransitionData& data, const Eigen::VectorXd& weights,
                      const HyperParameters& h, CvCache* /*cache*/) const override {
    // Leave-one-roll-out-out predictions of the weighted GP (Eq. 16-17) from one factorisation
    // of A = K + l D (D_ii = 1/w_i), by the block form of the GP leave-out identities (Rasmussen
    // and Williams, Sec. 5.4.2): with B = A^{-1}, the held-out block f has predictive mean
    // a_f - (B_ff)^{-1} (B a)_f and noisy-observation covariance (B_ff)^{-1}; removing the
    // observation noise l/w_i and adding the policy's l gives the policy variance.
    // B_ff = (L^{-1} E_f)^T (L^{-1} E_f) needs only triangular solves with the fold's columns.
    const KernelSpec kp = PolicyKernel(h);
    const Eigen::VectorXd w = NormalizePolicyWeights(weights);
    const double l = h.policy_noise_variance;
    Eigen::MatrixXd a = GaussianGram(kp, data.states, data.states);
    a.diagonal() += l * w.cwiseInverse();
    Eigen::LLT<Eigen::MatrixXd> llt(a);
    if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
    const Eigen::MatrixXd ba = llt.solve(data.policy_actions);  // B a
    const std::vector<std::vector<int>> fold_rows = PolicyFolds(data, 0);
    double loss = 0.0;
    for (const std::vector<int>& rows : fold_rows) {
      if (rows.empty()) continue;
      const int nf = static_cast<int>(rows.size());
      Eigen::MatrixXd e = Eigen::MatrixXd::Zero(data.size(), nf);
      for (int j = 0; j < nf; ++j) e(rows[j], j) = 1.0;
      const Eigen::MatrixXd z = llt.matrixL().solve(e);
      Eigen::LLT<Eigen::MatrixXd> block(z.transpose() * z);  // B_ff
      if (block.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
      const Eigen::MatrixXd af = TransitionData::Rows(data.policy_actions, rows);
      const Eigen::MatrixXd mean = af - block.solve(TransitionData::Rows(ba, rows));
      const Eigen::MatrixXd cov = block.solve(Eigen::MatrixXd::Identity(nf, nf));
      Eigen::VectorXd var(nf), wf(nf);
      for (int j = 0; j < nf; ++j) {
        wf(j) = w(rows[j]);
        var(j) = std::max(cov(j, j) - l / wf(j) + l, 1e-6 * l);
      }
      loss += HeldOutPolicyLoss(data, rows, af, mean, var, wf, l);
    }
    return loss / w.sum();
  }

 private:
  KernelSpec StateKernel(const HyperParameters& h) const {
    return {settings_.periodic, ExpandGroups(h.value_bandwidths, settings_.groups), 1.0};
  }
  KernelSpec EmbeddingStateKernel(const HyperParameters& h) const {
    return {settings_.periodic, ExpandGroups(EmbeddingStateBandwidths(h), settings_.groups), 1.0};
  }
  KernelSpec PolicyKernel(const HyperParameters& h) const {
    return {settings_.periodic, ExpandGroups(h.policy_bandwidths, settings_.groups),
            h.policy_prior_variance};
  }
  KernelSpec ActionKernel(const HyperParameters& h) const {
    return {std::vector<bool>(settings_.action_dim(), false), h.action_bandwidths, 1.0};
  }
  // K_sa = K_s(S, S) o K_a(A, A): the product kernel of Eq. 9-10 at the transitions' (s, a).
  // k_all is V's Gram over all window states; the state part reuses it when tied.
  Eigen::MatrixXd StateActionGram(const TransitionData& data, const HyperParameters& h,
                                  const Eigen::MatrixXd& k_all) const {
    const Eigen::MatrixXd k_s =
        h.embedding_state_bandwidths.empty()
            ? TransitionData::Rows(
                  Eigen::MatrixXd(TransitionData::Rows(k_all, data.state_row).transpose()),
                  data.state_row)
            : GaussianGram(EmbeddingStateKernel(h), data.states, data.states);
    return k_s.cwiseProduct(GaussianGram(ActionKernel(h), data.actions, data.actions));
  }
};

}  // namespace

std::unique_ptr<LearnerPath> MakeKernelPath(PathSettings settings) {
  return std::make_unique<KernelPath>(std::move(settings));
}

}  // namespace reps
