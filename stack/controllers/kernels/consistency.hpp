// The adaptive law's projection onto physically consistent parameters: the twin of
// stack/controllers/consistency.py (ConsistentProjection.__call__), which derives it and stays
// the reference. Every body's pseudo-inertia P(θ_i) = Σ_k θ_ik E_k must be positive
// semidefinite; an inconsistent estimate x is projected in the metric Γ'⁻¹ onto the
// intersection of the half-spaces uᵀ P u ≥ 0 of each round's most negative eigenvectors, by
// nonnegative least squares in their multipliers.
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <Eigen/Eigenvalues>

#include <array>
#include <limits>
#include <vector>

namespace stack_consistency {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;

// μ ≥ 0 minimising ½ μᵀ Q μ + bᵀ μ: Lawson and Hanson's active-set method for nonnegative
// least squares on its normal equations (stack.controllers.consistency.nnls); a column enters
// while its gradient w = −(Q μ + b) exceeds tol[j].
inline Vec nnls(const Mat & Q, const Vec & b, const Vec & tol, int max_iter) {
  const Eigen::Index k = b.size();
  Vec mu = Vec::Zero(k), s = Vec::Zero(k);
  std::vector<bool> passive(k, false);
  std::vector<Eigen::Index> idx;
  auto solve_passive = [&]() {
    idx.clear();
    for (Eigen::Index j = 0; j < k; ++j)
      if (passive[j]) idx.push_back(j);
    const auto n = static_cast<Eigen::Index>(idx.size());
    Mat Qp(n, n);
    Vec bp(n);
    for (Eigen::Index i = 0; i < n; ++i) {
      bp[i] = -b[idx[i]];
      for (Eigen::Index j = 0; j < n; ++j) Qp(i, j) = Q(idx[i], idx[j]);
    }
    const Vec sp = Qp.completeOrthogonalDecomposition().solve(bp);  // (as lstsq)
    s.setZero();
    for (Eigen::Index i = 0; i < n; ++i) s[idx[i]] = sp[i];
  };
  for (int iter = 0; iter < max_iter; ++iter) {
    const Vec w = -(Q * mu + b);
    Eigen::Index j_max = -1;
    for (Eigen::Index j = 0; j < k; ++j)
      if (!passive[j] && w[j] > tol[j] && (j_max < 0 || w[j] / tol[j] > w[j_max] / tol[j_max]))
        j_max = j;
    if (j_max < 0) break;
    passive[j_max] = true;
    for (int inner = 0; inner < 3 * static_cast<int>(k) + 3; ++inner) {
      solve_passive();
      bool positive = true;
      for (Eigen::Index j = 0; j < k; ++j)
        if (passive[j] && s[j] <= 0) positive = false;
      if (positive) break;
      double alpha = std::numeric_limits<double>::infinity();
      Eigen::Index leaving = -1;
      for (Eigen::Index j = 0; j < k; ++j)
        if (passive[j] && s[j] <= 0 && mu[j] / (mu[j] - s[j]) < alpha)
          alpha = mu[j] / (mu[j] - s[j]), leaving = j;
      mu += alpha * (s - mu);
      const double zero = 1e-14 * mu.cwiseAbs().maxCoeff();
      for (Eigen::Index j = 0; j < k; ++j)
        if (passive[j] && (j == leaving || mu[j] <= zero)) passive[j] = false, mu[j] = 0.0;
    }
    for (Eigen::Index j = 0; j < k; ++j) mu[j] = passive[j] ? s[j] : 0.0;
  }
  return mu;
}

struct Cut {
  Eigen::Index body;
  Eigen::Matrix<double, 10, 1> a;  // uᵀ P(θ_body) u = aᵀ θ_body
};

struct ConsistentProjection {
  Mat G;                              // Γ', the metric's inverse
  std::array<Eigen::Matrix4d, 10> E;  // P(θ_i) = Σ_k θ_ik E_k
  double tol = 0.0;  // TOL and ROUNDS of stack.controllers.consistency, given at construction
  int rounds = 0;
  long active_steps = 0, capped_steps = 0;
  int rounds_max = 0;
  void reset() { active_steps = capped_steps = rounds_max = 0; }

  Eigen::Matrix4d pseudo_inertia(const double * theta_i) const {
    Eigen::Matrix4d P = Eigen::Matrix4d::Zero();
    for (int k = 0; k < 10; ++k) P += theta_i[k] * E[k];
    return P;
  }

  // the bodies with λ_min(P) < −tol ‖P‖_F, with their most negative eigenvectors; a Cholesky
  // factor of P + tol ‖P‖_F 𝟙 settles the common, consistent case without an eigensolver
  void violations(const Vec & theta, std::vector<Eigen::Index> & bad,
                  std::vector<Eigen::Vector4d> & u) const {
    bad.clear(), u.clear();
    for (Eigen::Index b = 0; b < theta.size() / 10; ++b) {
      const Eigen::Matrix4d P = pseudo_inertia(theta.data() + 10 * b);
      const double norm = P.norm();
      if (norm == 0.0) continue;
      Eigen::LLT<Eigen::Matrix4d> llt(P + tol * norm * Eigen::Matrix4d::Identity());
      if (llt.info() == Eigen::Success) continue;
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> es(P);
      if (es.eigenvalues()[0] < -tol * norm) bad.push_back(b), u.push_back(es.eigenvectors().col(0));
    }
  }

  // x in place: unchanged when consistent, else its projection
  void operator()(Eigen::Ref<Vec> x) {
    std::vector<Eigen::Index> bad;
    std::vector<Eigen::Vector4d> u;
    violations(x, bad, u);
    if (bad.empty()) return;
    // min ½ ‖θ − x‖²_{Γ'⁻¹} s.t. a_jᵀ θ ≥ 0: θ = x + Γ' Aᵀ μ, μ ≥ 0 minimising
    // ½ μᵀ (A Γ' Aᵀ) μ + (A x)ᵀ μ
    const Eigen::Index p = x.size();
    std::vector<Cut> cuts;
    Vec theta = x, mu;
    Mat GAt;
    int round = 0;
    while (!bad.empty() && round < rounds) {
      for (size_t j = 0; j < bad.size(); ++j) {
        Cut c{bad[j], {}};
        for (int k = 0; k < 10; ++k) c.a[k] = u[j].dot(E[k] * u[j]);
        cuts.push_back(c);
      }
      const auto k = static_cast<Eigen::Index>(cuts.size());
      GAt.resize(p, k);
      Vec b(k), tol_cut(k);
      for (Eigen::Index j = 0; j < k; ++j) {
        const Cut & c = cuts[j];
        GAt.col(j) = G.middleCols(10 * c.body, 10) * c.a;
        const auto xb = x.segment<10>(10 * c.body);
        b[j] = c.a.dot(xb);
        tol_cut[j] = 1e-13 * c.a.cwiseAbs().sum() * xb.cwiseAbs().maxCoeff();
      }
      Mat Q(k, k);
      for (Eigen::Index j = 0; j < k; ++j)
        Q.col(j) = cuts[j].a.transpose() * GAt.middleRows(10 * cuts[j].body, 10);
      Q = 0.5 * (Q + Q.transpose()).eval();
      mu = nnls(Q, b, tol_cut, 50 * static_cast<int>(k));
      theta = x + GAt * mu;
      ++round;
      violations(theta, bad, u);
    }
    x = theta;
    ++active_steps;
    rounds_max = std::max(rounds_max, round);
    capped_steps += !bad.empty();
  }
};

}  // namespace stack_consistency
