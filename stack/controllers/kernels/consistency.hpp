// The adaptive law's projection onto physically consistent parameters: the twin of
// stack/controllers/consistency.py (ConsistentProjection.__call__), which derives it and stays
// the reference. Every body's pseudo-inertia P(θ_i) = Σ_k θ_ik E_k must be positive
// semidefinite; an inconsistent estimate x is projected in the metric Γ'⁻¹ onto the
// intersection of the half-spaces uᵀ P u ≥ 0 of each round's most negative eigenvectors, by
// nonnegative least squares in their multipliers.
//
// As Python's, with the work of a step kept for the next round and the next step: each
// round computes the metric products (Γ' aⱼ, the dual's Q) of its new cuts only, the NNLS
// resumes from the last round's multipliers and passive set (still the optimum of the cuts
// before, so a valid Lawson-Hanson state; the projected point is the same, unique optimum),
// its passive systems are solved by Cholesky factors in place (a complete orthogonal
// decomposition where a factor fails, as lstsq does), and every buffer is sized once.
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <array>
#include <limits>
#include <vector>

namespace stack_consistency {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;

struct ConsistentProjection {
  Mat G;                              // Γ', the metric's inverse
  std::array<Eigen::Matrix4d, 10> E;  // P(θ_i) = Σ_k θ_ik E_k
  // the projection's stop (where its rounds end: TOL or δ/10), ROUNDS and the layer δ of
  // stack.controllers.consistency.ConsistentProjection
  double stop = 0.0;
  int rounds = 0;
  double layer = 0.0;
  long active_steps = 0, capped_steps = 0;
  int rounds_max = 0;
  void reset() {
    active_steps = capped_steps = rounds_max = 0;
    bounds_.clear();
  }

  Eigen::Matrix4d pseudo_inertia(const double * theta_i) const {
    Eigen::Matrix4d P = Eigen::Matrix4d::Zero();
    for (int k = 0; k < 10; ++k) P += theta_i[k] * E[k];
    return P;
  }

  // the bodies with λ_min(P) < −threshold ‖P‖_F, with their most negative eigenvectors (in
  // bad_, u_); a Cholesky factor of P + threshold ‖P‖_F 𝟙 settles the common, consistent case
  // without an eigensolver
  bool violations(const Vec & theta, double threshold) {
    bad_.clear(), u_.clear();
    for (Eigen::Index b = 0; b < theta.size() / 10; ++b) {
      const Eigen::Matrix4d P = pseudo_inertia(theta.data() + 10 * b);
      const double norm = P.norm();
      if (norm == 0.0) continue;
      Eigen::LLT<Eigen::Matrix4d> llt(P + threshold * norm * Eigen::Matrix4d::Identity());
      if (llt.info() == Eigen::Success) continue;
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> es(P);
      if (es.eigenvalues()[0] < -threshold * norm)
        bad_.push_back(b), u_.push_back(es.eigenvectors().col(0));
    }
    return !bad_.empty();
  }

  // λ_min(P) < −threshold ‖P‖_F, by its eigenvalues (after a failed factor)
  static bool violations_of(const Eigen::Matrix4d & P, double norm, double threshold) {
    return Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d>(P, Eigen::EigenvaluesOnly)
               .eigenvalues()[0] < -threshold * norm;
  }

  // whether every body of x is in the layer, λ_min(P) ≥ −δ ‖P‖_F (as violations(x, layer)
  // finds none), checking only the bodies whose bound does not settle it. Each body keeps
  // lower bounds on λ_min(P) and ‖P‖_F from its last check, lowered on every step by
  // c ‖Δθ_i‖ (Weyl: λ_min(P + ΔP) ≥ λ_min(P) − ‖ΔP‖₂, and ‖ΔP‖₂ ≤ ‖ΔP‖_F ≤ c ‖Δθ_i‖ with c
  // the norm of the map θ_i ↦ P): while λ_min's bound is at least −δ times the norm's, the
  // body is in the layer, and no factor is needed. A check that passes at half the layer
  // leaves a margin of δ/2 ‖P‖_F for the steps after.
  bool in_layer(const Vec & x) {
    const Eigen::Index bodies = x.size() / 10;
    if (lipschitz_ < 0.0) {
      Eigen::Matrix<double, 16, 10> L;
      for (int k = 0; k < 10; ++k) L.col(k) = E[k].reshaped();
      lipschitz_ = Eigen::JacobiSVD<Eigen::Matrix<double, 16, 10>>(L).singularValues()[0];
    }
    const bool tracked = bounds_.size() == static_cast<size_t>(bodies);
    if (!tracked) bounds_.assign(bodies, {-1.0, 0.0}), last_ = x;
    bool inside = true;
    for (Eigen::Index b = 0; b < bodies && inside; ++b) {
      Bound & bound = bounds_[b];
      const double drift = lipschitz_ * (x.segment<10>(10 * b) - last_.segment<10>(10 * b)).norm();
      bound.lambda -= drift, bound.norm -= drift;
      if (tracked && bound.lambda >= -layer * std::max(bound.norm, 0.0)) continue;
      const Eigen::Matrix4d P = pseudo_inertia(x.data() + 10 * b);
      const double norm = P.norm();
      bound = {0.0, norm};
      if (norm == 0.0) continue;
      for (const double share : {0.5, 1.0}) {
        bound.lambda = -share * layer * norm;
        if (Eigen::LLT<Eigen::Matrix4d>(P - bound.lambda * Eigen::Matrix4d::Identity()).info() ==
            Eigen::Success)
          break;
        if (share == 1.0 && violations_of(P, norm, layer)) inside = false;
      }
    }
    if (inside) last_ = x;
    else bounds_.clear();  // projected: every body checked afresh on the next step
    return inside;
  }

  // x in place: unchanged when in C_δ, else its projection onto C
  void operator()(Eigen::Ref<Vec> x) {
    if (layer > stop && in_layer(x)) return;
    if (!violations(x, stop)) return;
    size_for(x.size());
    // min ½ ‖θ − x‖²_{Γ'⁻¹} s.t. a_jᵀ θ ≥ 0: θ = x + Γ' Aᵀ μ, μ ≥ 0 minimising
    // ½ μᵀ (A Γ' Aᵀ) μ + (A x)ᵀ μ
    Eigen::Index k = 0;
    int round = 0;
    while (!bad_.empty() && round < rounds) {
      const Eigen::Index k0 = k;
      for (size_t j = 0; j < bad_.size(); ++j, ++k) {
        const Eigen::Index body = bad_[j];
        auto a = A_.col(k);
        for (int m = 0; m < 10; ++m) a[m] = u_[j].dot(E[m] * u_[j]);
        body_[k] = body;
        GAt_.col(k).noalias() = G.middleCols(10 * body, 10) * a;
        const auto xb = x.segment<10>(10 * body);
        b_[k] = a.dot(xb);
        cut_tol_[k] = 1e-13 * a.cwiseAbs().sum() * xb.cwiseAbs().maxCoeff();
        mu_[k] = 0.0, passive_[k] = false;
      }
      for (Eigen::Index j = k0; j < k; ++j)
        for (Eigen::Index i = 0; i <= j; ++i)
          Q_(i, j) = Q_(j, i) = 0.5 * (A_.col(i).dot(GAt_.block(10 * body_[i], j, 10, 1).col(0)) +
                                       A_.col(j).dot(GAt_.block(10 * body_[j], i, 10, 1).col(0)));
      nnls(k, 50 * static_cast<int>(k));
      theta_ = x;
      theta_.noalias() += GAt_.leftCols(k) * mu_.head(k);
      ++round;
      violations(theta_, stop);
    }
    x = theta_;
    ++active_steps;
    rounds_max = std::max(rounds_max, round);
    capped_steps += !bad_.empty();
  }

 private:
  struct Bound {
    double lambda, norm;  // lower bounds on a body's λ_min(P) and ‖P‖_F (in_layer)
  };
  std::vector<Bound> bounds_;  // per body; empty: none yet
  Vec last_;                   // the estimate the bounds are of
  double lipschitz_ = -1.0;    // c, the 2-norm of θ_i ↦ P (16 × 10); < 0: not yet computed
  // the cuts so far: A_ (10 × k) their vectors aⱼ (uᵀ P(θ_body) u = aⱼᵀ θ_body), body_ theirs,
  // GAt_ (p × k) Γ' Aᵀ, Q_ = A Γ' Aᵀ, b_ = A x, cut_tol_ the NNLS's tolerances
  Eigen::Matrix<double, 10, Eigen::Dynamic> A_;
  std::vector<Eigen::Index> body_, bad_, idx_;
  std::vector<Eigen::Vector4d> u_;
  std::vector<bool> passive_;
  Mat GAt_, Q_, Qp_;
  Vec b_, cut_tol_, mu_, s_, w_, rhs_, theta_;

  // a passive system whose squared Cholesky pivots span more than 1/kWellPosed is solved
  // rank-revealing, as lstsq does: the factor of a nearly singular one gives other
  // multipliers, and points up to 1e-5 away (measured on UR5)
  static constexpr double kWellPosed = 1e-10;

  void size_for(Eigen::Index p) {
    const Eigen::Index cuts = static_cast<Eigen::Index>(rounds) * (p / 10);
    if (GAt_.rows() == p && GAt_.cols() == cuts) return;
    A_.resize(10, cuts), GAt_.resize(p, cuts), Q_.resize(cuts, cuts), Qp_.resize(cuts, cuts);
    body_.resize(cuts), passive_.resize(cuts), idx_.reserve(cuts);
    for (Vec * v : {&b_, &cut_tol_, &mu_, &s_, &w_, &rhs_}) v->resize(cuts);
    theta_.resize(p);
  }

  // s_ on the passive set: the minimiser of ½ μᵀ Q μ + bᵀ μ over it, others 0
  void solve_passive(Eigen::Index k) {
    idx_.clear();
    for (Eigen::Index j = 0; j < k; ++j)
      if (passive_[j]) idx_.push_back(j);
    const auto n = static_cast<Eigen::Index>(idx_.size());
    auto Qp = Qp_.topLeftCorner(n, n);
    auto rhs = rhs_.head(n);
    for (Eigen::Index i = 0; i < n; ++i) {
      rhs[i] = -b_[idx_[i]];
      for (Eigen::Index j = 0; j < n; ++j) Qp(i, j) = Q_(idx_[i], idx_[j]);
    }
    Eigen::LLT<Eigen::Ref<Mat>> llt(Qp);  // in place: no allocation
    const auto pivots = Qp.diagonal().cwiseAbs2();  // L's diagonal, squared
    if (llt.info() == Eigen::Success && pivots.minCoeff() > kWellPosed * pivots.maxCoeff()) {
      llt.solveInPlace(rhs);
    } else {  // a (nearly) singular passive system: the least-squares solution, as lstsq
      Mat Qs(n, n);
      for (Eigen::Index i = 0; i < n; ++i)
        for (Eigen::Index j = 0; j < n; ++j) Qs(i, j) = Q_(idx_[i], idx_[j]);
      rhs = Qs.completeOrthogonalDecomposition().solve(Vec(rhs));
    }
    s_.head(k).setZero();
    for (Eigen::Index i = 0; i < n; ++i) s_[idx_[i]] = rhs[i];
  }

  // μ ≥ 0 minimising ½ μᵀ Q μ + bᵀ μ over the first k cuts, resumed from mu_ and passive_:
  // Lawson and Hanson's active-set method for nonnegative least squares on its normal
  // equations (stack.controllers.consistency.nnls); a column enters while its gradient
  // w = −(Q μ + b) exceeds cut_tol_[j]
  void nnls(Eigen::Index k, int max_iter) {
    auto mu = mu_.head(k), s = s_.head(k), w = w_.head(k);
    for (int iter = 0; iter < max_iter; ++iter) {
      w.noalias() = -(Q_.topLeftCorner(k, k) * mu);
      w -= b_.head(k);
      Eigen::Index j_max = -1;
      for (Eigen::Index j = 0; j < k; ++j)
        if (!passive_[j] && w[j] > cut_tol_[j] &&
            (j_max < 0 || w[j] / cut_tol_[j] > w[j_max] / cut_tol_[j_max]))
          j_max = j;
      if (j_max < 0) break;
      passive_[j_max] = true;
      for (int inner = 0; inner < 3 * static_cast<int>(k) + 3; ++inner) {
        solve_passive(k);
        bool positive = true;
        for (Eigen::Index j = 0; j < k; ++j)
          if (passive_[j] && s[j] <= 0) positive = false;
        if (positive) break;
        double alpha = std::numeric_limits<double>::infinity();
        Eigen::Index leaving = -1;
        for (Eigen::Index j = 0; j < k; ++j)
          if (passive_[j] && s[j] <= 0 && mu[j] / (mu[j] - s[j]) < alpha)
            alpha = mu[j] / (mu[j] - s[j]), leaving = j;
        mu += alpha * (s - mu);
        const double zero = 1e-14 * mu.cwiseAbs().maxCoeff();
        for (Eigen::Index j = 0; j < k; ++j)
          if (passive_[j] && (j == leaving || mu[j] <= zero)) passive_[j] = false, mu[j] = 0.0;
      }
      for (Eigen::Index j = 0; j < k; ++j) mu[j] = passive_[j] ? s[j] : 0.0;
    }
  }
};

}  // namespace stack_consistency
