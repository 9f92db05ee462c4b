// The random-Fourier-feature path (Sec. 2.7): V, the embedding input psi(s, a) and the policy
// each get their own feature map; the dual works in the numerical range of the V features
// reduced to their leading principal components (LearnerOptions::value_basis_ratio, or the
// coarser PCA of Sec. 3.8).
#include <cmath>
#include <limits>
#include <memory>
#include <thread>
#include <utility>

#include "Eigen/Cholesky"
#include "absl/strings/str_cat.h"
#include "client/runtime/feature_map.h"
#include "client/runtime/status_macros.h"
#include "server/learner/embedding.h"
#include "server/learner/feature_stats.h"
#include "server/learner/linalg.h"
#include "server/learner/nystrom.h"
#include "server/learner/paths.h"
#include "server/learner/policy_fit.h"

namespace reps {
namespace {

// Numerical range of the V features for the embedding objective (eigenvalue ratio of Z^T Z).
constexpr double kValueRangeTolerance = 1e-10;

class FeaturePath : public LearnerPath {
 public:
  explicit FeaturePath(PathSettings s) : LearnerPath(std::move(s)) {}

  absl::StatusOr<Design> BuildDesign(const TransitionData& data,
                                     const HyperParameters& h) const override {
    if (settings_.transition_model == TransitionModel::kSamples) {
      // E[y(s') | s_i, a_i] = y(s'_i): no embedding, no predict_next.
      ASSIGN_OR_RETURN(ValueBasis vb, MakeValueBasis(data, h));
      const Eigen::MatrixXd next = TransitionData::Rows(vb.y_all, data.next_row);
      return BasisDesign(data, std::move(vb), next);
    }
    ASSIGN_OR_RETURN(FeatureFunction sa_map, StateActionMap(h));
    // Eq. 9-10 as ridge regression from psi(s, a) onto y(s'): Psi^T Psi, Psi^T Y', a solve and
    // the predictions Psi W. Psi and Psi^T Psi do not depend on V's basis, so a second thread
    // computes them while this one builds the basis (the same numbers as in turn).
    const Eigen::MatrixXd sa = StateActions(data);
    std::unique_ptr<BlockFeatures> psi;
    Eigen::MatrixXd psi_gram;
    std::thread embedding_gram([&] {
      psi = std::make_unique<BlockFeatures>(sa_map, sa, /*hold=*/true);
      psi_gram = psi->Stats().gram;
    });
    absl::StatusOr<ValueBasis> value_basis = MakeValueBasis(data, h);
    embedding_gram.join();
    if (!value_basis.ok()) return value_basis.status();
    ValueBasis& vb = *value_basis;
    psi_gram.diagonal().array() += h.embedding_regularizer;
    Eigen::LLT<Eigen::MatrixXd> llt(psi_gram);
    if (llt.info() != Eigen::Success) {
      return absl::InternalError(absl::StrCat(
          "embedding: Cholesky of Psi^T Psi + l_C I failed (l_C = ", h.embedding_regularizer, ")"));
    }
    Eigen::MatrixXd embedding_weights =
        llt.solve(psi->Cross(TransitionData::Rows(vb.y_all, data.next_row)));  // L_sa x k
    const Eigen::MatrixXd predicted = psi->Project(embedding_weights);
    Design d = BasisDesign(data, std::move(vb), predicted);
    d.predict_next = [sa_map = std::move(sa_map), ew = std::move(embedding_weights)](
                         const Eigen::MatrixXd& states,
                         const Eigen::MatrixXd& actions) -> Eigen::MatrixXd {
      Eigen::MatrixXd q(states.rows(), states.cols() + actions.cols());
      q << states, actions;
      return ProjectFeatures(sa_map, q, ew);
    };
    return d;
  }

  absl::StatusOr<FittedPolicy> FitPolicy(const TransitionData& data,
                                         const Eigen::VectorXd& weights,
                                         const HyperParameters& h) const override {
    ASSIGN_OR_RETURN(FeatureMap map, PolicyMap(h));
    const Eigen::VectorXd w = NormalizePolicyWeights(weights);
    const FeatureStats stats = AccumulateFeatureStats(map, data.states, w, data.policy_actions);
    ASSIGN_OR_RETURN(GaussianPolicy policy,
                     FitFeaturePolicyFromStats(map, stats.gram, stats.cross,
                                               h.policy_prior_variance, h.policy_noise_variance,
                                               settings_.bounds));
    FittedPolicy out;
    out.feature_policy = policy;
    out.policy = std::make_shared<GaussianPolicy>(std::move(policy));
    return out;
  }

  std::unique_ptr<CvCache> NewCache() const override { return std::make_unique<Cache>(); }

  double EmbeddingCvError(const TransitionData& data, const HyperParameters& h,
                          CvCache* cache) const override {
    // Paper Sec. 2.6: sum_i |phi(s~)^T phi(s'_i) - phi(s~)^T C psi(s_i, a_i)|^2 over held-out i,
    // i.e. e_i^T G e_i with G = Z~^T Z~ the Gram of the V features over all window states. In
    // the eigenbasis of G (its numerical range) this is sum_j lambda_j (e_i . v_j)^2.
    // Everything but the regulariser depends only on the bandwidths: cached per bandwidths.
    Cache local;
    Cache& c = cache != nullptr ? static_cast<Cache&>(*cache) : local;
    const std::vector<double> key =
        Concat(Concat(h.value_bandwidths, EmbeddingStateBandwidths(h)), h.action_bandwidths);
    if (!c.embedding_valid || c.embedding_key != key) {
      c.embedding_valid = false;
      absl::StatusOr<ValueBasis> vb = MakeValueBasis(data, h, /*for_embedding_cv=*/true);
      absl::StatusOr<FeatureFunction> sa_map = StateActionMap(h);
      if (!vb.ok() || !sa_map.ok()) return std::numeric_limits<double>::infinity();
      const Eigen::MatrixXd psi = sa_map->FeaturesBatch(StateActions(data));
      const Eigen::MatrixXd y_next = TransitionData::Rows(vb->y_all, data.next_row);
      const std::vector<std::vector<int>> folds = TwoFolds(data.num_rollouts);
      std::vector<int> fold_of(data.num_rollouts);
      for (int f = 0; f < 2; ++f) {
        for (int k : folds[f]) fold_of[k] = f;
      }
      for (int f = 0; f < 2; ++f) {
        std::vector<int> train, test;
        for (int i = 0; i < data.size(); ++i) {
          (fold_of[data.rollout[i]] == f ? test : train).push_back(i);
        }
        const Eigen::MatrixXd psi_train = TransitionData::Rows(psi, train);
        c.folds[f].gram = GramOfColumns(psi_train);
        c.folds[f].psi_targets = psi_train.transpose() * TransitionData::Rows(y_next, train);
        c.folds[f].psi_test = TransitionData::Rows(psi, test);
        c.folds[f].targets_test = TransitionData::Rows(y_next, test);
      }
      c.weights = vb->eigenvalues;
      c.embedding_key = key;
      c.embedding_valid = true;
    }
    double total = 0.0;
    for (const Cache::Fold& fold : c.folds) {
      Eigen::MatrixXd g = fold.gram;
      g.diagonal().array() += h.embedding_regularizer;
      Eigen::LLT<Eigen::MatrixXd> llt(g);
      if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
      const Eigen::MatrixXd err = fold.targets_test - fold.psi_test * llt.solve(fold.psi_targets);
      total += (err.array().square().rowwise() * c.weights.transpose().array()).sum();
    }
    return total / data.size();
  }

  double PolicyCvLoss(const TransitionData& data, const Eigen::VectorXd& weights,
                      const HyperParameters& h, CvCache* cache) const override {
    // Leave-one-roll-out-out predictive log-likelihood of Eq. 15, weighted by w. In the
    // eigenbasis of G_w = Phi^T W Phi (its numerical range; beyond it phi of the window states
    // vanishes and only the prior remains) the posterior is diagonal,
    // S = V diag(1/(beta lambda + alpha)) V^T, and removing fold f is a rank-n_f downdate
    // handled with the Woodbury identity on n_f x n_f systems. The eigenbasis depends only on
    // the bandwidths (and the weights): cached per bandwidths, so prior and noise are cheap.
    Cache local;
    Cache& c = cache != nullptr ? static_cast<Cache&>(*cache) : local;
    const Eigen::VectorXd w = NormalizePolicyWeights(weights);
    if (!c.policy_valid || c.policy_key != h.policy_bandwidths) {
      c.policy_valid = false;
      absl::StatusOr<FeatureMap> map = PolicyMap(h);
      if (!map.ok()) return std::numeric_limits<double>::infinity();
      const Eigen::MatrixXd phi = map->FeaturesBatch(data.states);
      const RangeEigen re = RangeEigenDecomposition(WeightedGramOfColumns(phi, w), 1e-10);
      c.f = phi * re.vectors;  // n x k
      c.eigenvalues = re.eigenvalues;
      c.fwa = c.f.transpose() * (w.asDiagonal() * data.policy_actions);  // k x A
      c.policy_key = h.policy_bandwidths;
      c.policy_valid = true;
    }
    const Eigen::MatrixXd& f = c.f;
    const double beta = 1.0 / h.policy_noise_variance, alpha = 1.0 / h.policy_prior_variance;
    const Eigen::VectorXd dvec = (beta * c.eigenvalues.array() + alpha).inverse().matrix();
    const Eigen::MatrixXd c_all = beta * c.fwa;
    const std::vector<std::vector<int>> fold_rows = PolicyFolds(data, 0);
    double loss = 0.0;
    for (const std::vector<int>& rows : fold_rows) {
      if (rows.empty()) continue;
      const Eigen::MatrixXd ff = TransitionData::Rows(f, rows);        // n_f x k
      const Eigen::MatrixXd af = TransitionData::Rows(data.policy_actions, rows);
      Eigen::VectorXd wf(rows.size());
      for (std::size_t j = 0; j < rows.size(); ++j) wf(j) = w(rows[j]);
      const Eigen::VectorXd sw = (beta * wf).cwiseSqrt();
      const Eigen::MatrixXd fd = ff * dvec.asDiagonal();                 // Phi_f S in V coords
      const Eigen::MatrixXd cmat = fd * ff.transpose();                  // Phi_f S Phi_f^T
      const Eigen::MatrixXd cvec = c_all - beta * ff.transpose() * (wf.asDiagonal() * af);
      const Eigen::MatrixXd mean0 = fd * cvec;                            // Phi_f S c
      Eigen::MatrixXd m = -(sw.asDiagonal() * cmat * sw.asDiagonal());
      m.diagonal().array() += 1.0;                                       // I - U S U^T
      Eigen::LLT<Eigen::MatrixXd> llt(m);
      if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
      const Eigen::MatrixXd q = cmat * sw.asDiagonal();                  // Phi_f S U_f^T
      const Eigen::MatrixXd mean = mean0 + q * llt.solve(sw.asDiagonal() * mean0);
      const Eigen::MatrixXd lq = llt.matrixL().solve(q.transpose());
      const Eigen::VectorXd var = cmat.diagonal() + lq.colwise().squaredNorm().transpose() +
                                  Eigen::VectorXd::Constant(rows.size(), h.policy_noise_variance);
      loss += HeldOutPolicyLoss(data, rows, af, mean, var, wf, h.policy_noise_variance);
    }
    return loss / w.sum();
  }

 private:
  struct Cache : CvCache {
    struct Fold {
      Eigen::MatrixXd gram;          // Psi_train^T Psi_train
      Eigen::MatrixXd psi_targets;   // Psi_train^T Y'_train
      Eigen::MatrixXd psi_test;      // Psi_test
      Eigen::MatrixXd targets_test;  // Y'_test
    };
    bool embedding_valid = false;
    std::vector<double> embedding_key;
    Fold folds[2];
    Eigen::VectorXd weights;  // eigenvalues of the V-feature Gram
    bool policy_valid = false;
    std::vector<double> policy_key;
    Eigen::MatrixXd f;            // Phi V
    Eigen::VectorXd eigenvalues;  // of Phi^T W Phi
    Eigen::MatrixXd fwa;          // (Phi V)^T W A
  };

  static std::vector<double> Concat(std::vector<double> a, const std::vector<double>& b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
  }

  struct ValueBasis {
    FeatureFunction map;
    Eigen::MatrixXd projection;   // L_v x k, orthonormal columns
    Eigen::VectorXd eigenvalues;  // k: eigenvalues of the feature Gram on those columns
    Eigen::MatrixXd y_all;        // all_states x k
  };

  // The design of Eq. 14 on `vb` with `predicted_next` (n x k) as E[y(s') | s_i, a_i], its
  // initial-state mean and its basis; predict_next is left to the caller.
  Design BasisDesign(const TransitionData& data, ValueBasis vb,
                     const Eigen::MatrixXd& predicted_next) const {
    Design d;
    d.initial_mean = TransitionData::Rows(vb.y_all, data.initial_row).colwise().mean().transpose();
    d.design = BellmanDesign(TransitionData::Rows(vb.y_all, data.state_row), predicted_next,
                             d.initial_mean, settings_.gamma);
    d.basis = [map = std::move(vb.map), proj = std::move(vb.projection)](
                  const Eigen::MatrixXd& states) -> Eigen::MatrixXd {
      return ProjectFeatures(map, states, proj);
    };
    return d;
  }

  absl::StatusOr<ValueBasis> MakeValueBasis(const TransitionData& data, const HyperParameters& h,
                                            bool for_embedding_cv = false) const {
    ASSIGN_OR_RETURN(FeatureFunction map, ValueMap(h));
    // Held when they fit: the Gram and the projection below both need them.
    const BlockFeatures z(map, data.all_states, /*hold=*/true);
    const FeatureStats stats = z.Stats();
    RangeEigen re;
    if (for_embedding_cv) {
      // The embedding objective weighs prediction errors by the Gram of all V features.
      re = RangeEigenDecomposition(stats.gram, kValueRangeTolerance);
    } else {
      // Principal components of the features (LearnerOptions::value_basis_ratio, Sec. 3.8):
      // the covariance Z^T Z - M m m^T. Only directions matter: a constant added to V leaves
      // delta unchanged.
      const double m = static_cast<double>(data.all_states.rows());
      const Eigen::VectorXd mean = stats.sum / m;
      re = RangeEigenDecomposition(stats.gram - m * mean * mean.transpose(),
                                   settings_.value_basis_ratio, settings_.value_basis_components);
    }
    Eigen::MatrixXd y_all = z.Project(re.vectors);
    return ValueBasis{std::move(map), std::move(re.vectors), std::move(re.eigenvalues),
                      std::move(y_all)};
  }

  // Nystrom features at `inducing` when it has rows (LearnerMethod::kNystromDual), random
  // Fourier features otherwise.
  static absl::StatusOr<FeatureFunction> MapOf(std::vector<bool> periodic, std::vector<double> bw,
                                               const Eigen::MatrixXd& inducing, int num_features,
                                               uint64_t seed, FeatureDraw draw) {
    if (inducing.rows() > 0) {
      ASSIGN_OR_RETURN(NystromMap m,
                       NystromMap::Create({std::move(periodic), std::move(bw), 1.0}, inducing));
      return FeatureFunction::Of(std::move(m));
    }
    ASSIGN_OR_RETURN(FeatureMap map,
                     FeatureMap::Create({std::move(periodic), std::move(bw), num_features, seed,
                                         draw}));
    return FeatureFunction::Of(std::move(map));
  }

  // V's features.
  absl::StatusOr<FeatureFunction> ValueMap(const HyperParameters& h) const {
    return MapOf(settings_.periodic, ExpandGroups(h.value_bandwidths, settings_.groups),
                 settings_.value_inducing, settings_.num_features_value, settings_.seed_value,
                 settings_.draw_value);
  }

  // psi(s, a).
  absl::StatusOr<FeatureFunction> StateActionMap(const HyperParameters& h) const {
    std::vector<bool> periodic = settings_.periodic;
    std::vector<double> bw = ExpandGroups(EmbeddingStateBandwidths(h), settings_.groups);
    for (int a = 0; a < settings_.action_dim(); ++a) {
      periodic.push_back(false);
      bw.push_back(h.action_bandwidths[a]);
    }
    return MapOf(std::move(periodic), std::move(bw), settings_.embedding_inducing,
                 settings_.num_features_embedding, settings_.seed_embedding,
                 settings_.draw_embedding);
  }

  absl::StatusOr<FeatureMap> PolicyMap(const HyperParameters& h) const {
    return FeatureMap::Create({settings_.periodic,
                               ExpandGroups(h.policy_bandwidths, settings_.groups),
                               settings_.num_features_policy, settings_.seed_policy});
  }

  static Eigen::MatrixXd StateActions(const TransitionData& data) { return data.StateActions(); }
};

}  // namespace

std::unique_ptr<LearnerPath> MakeFeaturePath(PathSettings settings) {
  return std::make_unique<FeaturePath>(std::move(settings));
}

}  // namespace reps
