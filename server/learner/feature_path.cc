// The random-Fourier-feature path (Sec. 2.7): V, the embedding input psi(s, a) and the policy
// each get their own feature map; the dual works in the numerical range of the V features
// (or their leading principal components, Sec. 3.8), which leaves delta unchanged (exact path)
// or drops the weak directions on purpose (PCA).
#include <cmath>
#include <limits>
#include <utility>

#include "Eigen/Cholesky"
#include "absl/strings/str_cat.h"
#include "client/runtime/feature_map.h"
#include "client/runtime/status_macros.h"
#include "server/learner/embedding.h"
#include "server/learner/linalg.h"
#include "server/learner/paths.h"
#include "server/learner/policy_fit.h"

namespace reps {
namespace {

// Numerical range of the V features kept for the dual (eigenvalue ratio of Z^T Z).
constexpr double kValueRangeTolerance = 1e-10;

class FeaturePath : public LearnerPath {
 public:
  explicit FeaturePath(PathSettings s) : LearnerPath(std::move(s)) {}

  absl::StatusOr<Design> BuildDesign(const TransitionData& data,
                                     const HyperParameters& h) const override {
    ASSIGN_OR_RETURN(ValueBasis vb, MakeValueBasis(data, h));
    ASSIGN_OR_RETURN(FeatureMap sa_map, StateActionMap(h));
    const Eigen::MatrixXd psi = sa_map.FeaturesBatch(StateActions(data));
    ASSIGN_OR_RETURN(FeatureEmbedding emb, FeatureEmbedding::Fit(psi, h.embedding_regularizer));
    const Eigen::MatrixXd y_s = TransitionData::Rows(vb.y_all, data.state_row);
    const Eigen::MatrixXd y_next = TransitionData::Rows(vb.y_all, data.next_row);
    Design d;
    d.initial_mean = TransitionData::Rows(vb.y_all, data.initial_row).colwise().mean().transpose();
    d.design = BellmanDesign(y_s, emb.Predict(psi, y_next), d.initial_mean, settings_.gamma);
    d.basis = [map = std::move(vb.map), proj = std::move(vb.projection)](
                  const Eigen::MatrixXd& states) -> Eigen::MatrixXd {
      return map.FeaturesBatch(states) * proj;
    };
    return d;
  }

  absl::StatusOr<FittedPolicy> FitPolicy(const TransitionData& data,
                                         const Eigen::VectorXd& weights,
                                         const HyperParameters& h) const override {
    ASSIGN_OR_RETURN(FeatureMap map, PolicyMap(h));
    const Eigen::MatrixXd phi = map.FeaturesBatch(data.states);
    ASSIGN_OR_RETURN(GaussianPolicy policy,
                     FitFeaturePolicy(map, phi, data.actions, weights, h.policy_prior_variance,
                                      h.policy_noise_variance, settings_.bounds));
    FittedPolicy out;
    out.feature_policy = policy;
    out.policy = std::make_shared<GaussianPolicy>(std::move(policy));
    return out;
  }

  double EmbeddingCvError(const TransitionData& data, const HyperParameters& h) const override {
    // Paper Sec. 2.6: sum_i |phi(s~)^T phi(s'_i) - phi(s~)^T C psi(s_i, a_i)|^2 over held-out i,
    // i.e. e_i^T G e_i with G = Z~^T Z~ the Gram of the V features over all window states. In
    // the eigenbasis of G (its numerical range) this is sum_j lambda_j (e_i . v_j)^2.
    absl::StatusOr<ValueBasis> vb = MakeValueBasis(data, h, /*for_embedding_cv=*/true);
    absl::StatusOr<FeatureMap> sa_map = StateActionMap(h);
    if (!vb.ok() || !sa_map.ok()) return std::numeric_limits<double>::infinity();
    const Eigen::MatrixXd psi = sa_map->FeaturesBatch(StateActions(data));
    const Eigen::MatrixXd y_next = TransitionData::Rows(vb->y_all, data.next_row);
    const std::vector<std::vector<int>> folds = TwoFolds(data.num_rollouts);
    std::vector<int> fold_of(data.num_rollouts);
    for (int f = 0; f < 2; ++f) {
      for (int k : folds[f]) fold_of[k] = f;
    }
    double total = 0.0;
    for (int f = 0; f < 2; ++f) {
      std::vector<int> train, test;
      for (int i = 0; i < data.size(); ++i) (fold_of[data.rollout[i]] == f ? test : train).push_back(i);
      absl::StatusOr<FeatureEmbedding> emb =
          FeatureEmbedding::Fit(TransitionData::Rows(psi, train), h.embedding_regularizer);
      if (!emb.ok()) return std::numeric_limits<double>::infinity();
      const Eigen::MatrixXd pred =
          emb->Predict(TransitionData::Rows(psi, test), TransitionData::Rows(y_next, train));
      const Eigen::MatrixXd err = TransitionData::Rows(y_next, test) - pred;
      total += (err.array().square().rowwise() * vb->eigenvalues.transpose().array()).sum();
    }
    return total / data.size();
  }

  double PolicyCvLoss(const TransitionData& data, const Eigen::VectorXd& weights,
                      const HyperParameters& h) const override {
    // Leave-one-roll-out-out predictive log-likelihood of Eq. 15, weighted by w. In the
    // eigenbasis of G_w = Phi^T W Phi (its numerical range; beyond it phi of the window states
    // vanishes and only the prior remains) the posterior is diagonal,
    // S = V diag(1/(beta lambda + alpha)) V^T, and removing fold f is a rank-n_f downdate
    // handled with the Woodbury identity on n_f x n_f systems.
    absl::StatusOr<FeatureMap> map = PolicyMap(h);
    if (!map.ok()) return std::numeric_limits<double>::infinity();
    const Eigen::VectorXd w = NormalizePolicyWeights(weights);
    const Eigen::MatrixXd phi = map->FeaturesBatch(data.states);
    const RangeEigen re = RangeEigenDecomposition(WeightedGramOfColumns(phi, w), 1e-10);
    const Eigen::MatrixXd f = phi * re.vectors;  // n x k
    const double beta = 1.0 / h.policy_noise_variance, alpha = 1.0 / h.policy_prior_variance;
    const Eigen::VectorXd dvec = (beta * re.eigenvalues.array() + alpha).inverse().matrix();
    const Eigen::MatrixXd c_all = beta * f.transpose() * (w.asDiagonal() * data.actions);  // k x A
    std::vector<std::vector<int>> fold_rows(data.num_rollouts);
    for (int i = 0; i < data.size(); ++i) fold_rows[data.rollout[i]].push_back(i);
    double loss = 0.0;
    for (const std::vector<int>& rows : fold_rows) {
      if (rows.empty()) continue;
      const Eigen::MatrixXd ff = TransitionData::Rows(f, rows);        // n_f x k
      const Eigen::MatrixXd af = TransitionData::Rows(data.actions, rows);
      Eigen::VectorXd wf(rows.size());
      for (std::size_t j = 0; j < rows.size(); ++j) wf(j) = w(rows[j]);
      const Eigen::VectorXd sw = (beta * wf).cwiseSqrt();
      const Eigen::MatrixXd fd = ff * dvec.asDiagonal();                 // Phi_f S in V coords
      const Eigen::MatrixXd cmat = fd * ff.transpose();                  // Phi_f S Phi_f^T
      const Eigen::MatrixXd c = c_all - beta * ff.transpose() * (wf.asDiagonal() * af);
      const Eigen::MatrixXd mean0 = fd * c;                               // Phi_f S c
      Eigen::MatrixXd m = -(sw.asDiagonal() * cmat * sw.asDiagonal());
      m.diagonal().array() += 1.0;                                       // I - U S U^T
      Eigen::LLT<Eigen::MatrixXd> llt(m);
      if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
      const Eigen::MatrixXd q = cmat * sw.asDiagonal();                  // Phi_f S U_f^T
      const Eigen::MatrixXd mean = mean0 + q * llt.solve(sw.asDiagonal() * mean0);
      const Eigen::MatrixXd lq = llt.matrixL().solve(q.transpose());
      const Eigen::VectorXd var = cmat.diagonal() + lq.colwise().squaredNorm().transpose() +
                                  Eigen::VectorXd::Constant(rows.size(), h.policy_noise_variance);
      loss += WeightedGaussianLoss(af, mean, var, wf);
    }
    return loss / w.sum();
  }

 private:
  struct ValueBasis {
    FeatureMap map;
    Eigen::MatrixXd projection;   // L_v x k, orthonormal columns
    Eigen::VectorXd eigenvalues;  // k: eigenvalues of the feature Gram on those columns
    Eigen::MatrixXd y_all;        // all_states x k
  };

  absl::StatusOr<ValueBasis> MakeValueBasis(const TransitionData& data, const HyperParameters& h,
                                            bool for_embedding_cv = false) const {
    ASSIGN_OR_RETURN(FeatureMap map,
                     FeatureMap::Create({settings_.periodic,
                                         ExpandGroups(h.value_bandwidths, settings_.groups),
                                         settings_.num_features_value, settings_.seed_value}));
    const Eigen::MatrixXd z = map.FeaturesBatch(data.all_states);
    ValueBasis vb{std::move(map), {}, {}, {}};
    if (settings_.pca && !for_embedding_cv) {
      // Sec. 3.8: principal components of the features with eigenvalue >= ratio x largest.
      const Eigen::MatrixXd centred = z.rowwise() - z.colwise().mean();
      RangeEigen re = RangeEigenDecomposition(GramOfColumns(centred), settings_.pca_min_ratio);
      vb.projection = std::move(re.vectors);
      vb.eigenvalues = std::move(re.eigenvalues);
    } else {
      RangeEigen re = RangeEigenDecomposition(GramOfColumns(z), kValueRangeTolerance);
      vb.projection = std::move(re.vectors);
      vb.eigenvalues = std::move(re.eigenvalues);
    }
    vb.y_all = z * vb.projection;
    return vb;
  }

  absl::StatusOr<FeatureMap> StateActionMap(const HyperParameters& h) const {
    std::vector<bool> periodic = settings_.periodic;
    std::vector<double> bw = ExpandGroups(h.value_bandwidths, settings_.groups);
    for (int a = 0; a < settings_.action_dim(); ++a) {
      periodic.push_back(false);
      bw.push_back(h.action_bandwidths[a]);
    }
    return FeatureMap::Create({std::move(periodic), std::move(bw),
                               settings_.num_features_embedding, settings_.seed_embedding});
  }

  absl::StatusOr<FeatureMap> PolicyMap(const HyperParameters& h) const {
    return FeatureMap::Create({settings_.periodic,
                               ExpandGroups(h.policy_bandwidths, settings_.groups),
                               settings_.num_features_policy, settings_.seed_policy});
  }

  static Eigen::MatrixXd StateActions(const TransitionData& data) {
    Eigen::MatrixXd sa(data.size(), data.states.cols() + data.actions.cols());
    sa << data.states, data.actions;
    return sa;
  }
};

}  // namespace

std::unique_ptr<LearnerPath> MakeFeaturePath(PathSettings settings) {
  return std::make_unique<FeaturePath>(std::move(settings));
}

}  // namespace reps
