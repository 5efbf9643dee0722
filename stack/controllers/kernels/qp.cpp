// DenseQP (qp.hpp) on ProxQP's dense solver: the one kernel file that includes ProxQP's
// headers, and task_damping (its eigenvalues).

#include "qp.hpp"

#include <proxsuite/proxqp/dense/dense.hpp>

#include <Eigen/Eigenvalues>

namespace stack_qp {

double task_damping(const Mat & JJt, double rcond) {
  const Vec w = Eigen::SelfAdjointEigenSolver<Mat>(JJt, Eigen::EigenvaluesOnly).eigenvalues();
  const double threshold = rcond * std::max(w[w.size() - 1], std::numeric_limits<double>::min());
  if (w[0] >= threshold) return 0.0;
  const double r = std::max(w[0], 0.0) / threshold;
  return (1.0 - r * r) * threshold;
}

namespace {
const char * status_name(proxsuite::proxqp::QPSolverOutput status) {
  using S = proxsuite::proxqp::QPSolverOutput;
  switch (status) {
    case S::PROXQP_SOLVED: return "PROXQP_SOLVED";
    case S::PROXQP_MAX_ITER_REACHED: return "PROXQP_MAX_ITER_REACHED";
    case S::PROXQP_PRIMAL_INFEASIBLE: return "PROXQP_PRIMAL_INFEASIBLE";
    case S::PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: return "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE";
    case S::PROXQP_DUAL_INFEASIBLE: return "PROXQP_DUAL_INFEASIBLE";
    case S::PROXQP_NOT_RUN: return "PROXQP_NOT_RUN";
  }
  return "unknown";
}
}  // namespace

struct DenseQP::Problem : proxsuite::proxqp::dense::QP<double> {
  using proxsuite::proxqp::dense::QP<double>::QP;
};

DenseQP::DenseQP(Eigen::Index n, Eigen::Index n_in, const QPSettings & s)
    : n_(n), n_in_(n_in), settings_(s), qp_(make()) {}

DenseQP::~DenseQP() = default;

bool DenseQP::solve(const Mat & H, const Vec & g, const Mat & C, const Vec & l, const Vec & u,
                    const Vec & lb, const Vec & ub) {
  using proxsuite::nullopt;
  if (ready_) {
    qp_->update(H, g, nullopt, nullopt, C, l, u, lb, ub, false);
  } else {
    qp_->init(H, g, nullopt, nullopt, C, l, u, lb, ub);
    ready_ = true;
  }
  qp_->solve();
  if (!solved()) {
    qp_ = make();
    qp_->init(H, g, nullopt, nullopt, C, l, u, lb, ub);
    qp_->solve();
  }
  return solved();
}

bool DenseQP::solved() const {
  return qp_->results.info.status == proxsuite::proxqp::QPSolverOutput::PROXQP_SOLVED;
}
const char * DenseQP::status() const { return status_name(qp_->results.info.status); }
long DenseQP::iterations() const { return static_cast<long>(qp_->results.info.iter); }
const Vec & DenseQP::x() const { return qp_->results.x; }
const Vec & DenseQP::z() const { return qp_->results.z; }

std::unique_ptr<DenseQP::Problem> DenseQP::make() const {
  // PrimalDualLDLT always, as the Python body's DenseQP (stack/controllers/dense_qp.py says why)
  auto qp = std::make_unique<Problem>(n_, 0, n_in_, true,
                                      proxsuite::proxqp::DenseBackend::PrimalDualLDLT);
  auto & st = qp->settings;
  st.eps_abs = settings_.eps_abs, st.eps_rel = 0.0;
  st.eps_primal_inf = settings_.eps_primal_inf;
  st.default_rho = settings_.rho;
  st.max_iter = settings_.max_iter, st.max_iter_in = settings_.max_iter_in;
  st.initial_guess = proxsuite::proxqp::InitialGuessStatus::WARM_START_WITH_PREVIOUS_RESULT;
  return qp;
}

}  // namespace stack_qp
