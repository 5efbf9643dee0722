// ActiveSetQP (qp.hpp) on eiquadprog's EiquadprogFast: the one kernel file that includes its
// header (it defines macros of its own).

#include "qp.hpp"

#include <eiquadprog/eiquadprog-fast.hpp>

namespace stack_qp {

struct ActiveSetQP::Solver : eiquadprog::solvers::EiquadprogFast {};

ActiveSetQP::ActiveSetQP() : solver_(std::make_unique<Solver>()) {}

ActiveSetQP::~ActiveSetQP() = default;

bool ActiveSetQP::solve(const Mat & H, const Vec & g, const Mat & C, const Vec & l,
                        const Vec & u, const Vec & lb, const Vec & ub) {
  const Eigen::Index n = g.size(), m = C.rows();
  // the rows of [C; I] and their bounds, and how many bounds are finite on each side
  const auto row = [&](Eigen::Index i) -> Eigen::RowVectorXd {
    return i < m ? Eigen::RowVectorXd(C.row(i)) : Eigen::RowVectorXd::Unit(n, i - m);
  };
  const auto lower = [&](Eigen::Index i) { return i < m ? l[i] : lb[i - m]; };
  const auto upper = [&](Eigen::Index i) { return i < m ? u[i] : ub[i - m]; };
  Eigen::Index k = 0;
  for (Eigen::Index i = 0; i < m + n; ++i)
    k += std::isfinite(lower(i)) + std::isfinite(upper(i));
  // EiquadprogFast's form: CI x + ci0 ≥ 0; a lower bound G x − lo ≥ 0, an upper hi − G x ≥ 0
  CI_.resize(k, n), ci0_.resize(k);
  k = 0;
  for (Eigen::Index i = 0; i < m + n; ++i)
    if (std::isfinite(lower(i))) CI_.row(k) = row(i), ci0_[k++] = -lower(i);
  for (Eigen::Index i = 0; i < m + n; ++i)
    if (std::isfinite(upper(i))) CI_.row(k) = -row(i), ci0_[k++] = upper(i);
  CE_.resize(0, n), ce0_.resize(0);
  x_.resize(n);
  solver_->reset(static_cast<size_t>(n), 0, static_cast<size_t>(k));
  return solver_->solve_quadprog(H, g, CE_, ce0_, CI_, ci0_, x_) ==
         eiquadprog::solvers::EIQUADPROG_FAST_OPTIMAL;
}

long ActiveSetQP::iterations() const { return solver_->getIteratios(); }

long ActiveSetQP::active(double tol) const {
  const Vec & multipliers = solver_->getLagrangeMultipliers();
  long count = 0;
  for (size_t i = 0; i < solver_->getActiveSetSize(); ++i)
    count += multipliers[static_cast<Eigen::Index>(i)] > tol;
  return count;
}

}  // namespace stack_qp
