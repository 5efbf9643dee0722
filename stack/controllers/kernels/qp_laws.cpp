// The QP laws' kernels (stack.controllers.qp: the same QPs, settings and record; the docstring
// there derives them). Their state is the QPState that law.hpp declares without defining;
// ProxQP's solver is behind qp.hpp's DenseQP (qp.cpp).

#include "qp.hpp"

#include "law.hpp"

#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <boost/python/extract.hpp>

#include <Eigen/LU>

#include <algorithm>
#include <array>
#include <chrono>

namespace stack_laws {

// the QP laws: the limits kept, ProxQP's problems, the per-step record
struct QPState {
  stack_qp::JointBounds bounds;
  stack_qp::QPSettings settings;
  Vec tau_max;
  double w_slack = 0.0, w_slack_quadratic = 0.0, regularisation = 0.0, posture_weight = 0.0,
         active_tol = 0.0, torque_rounding = 0.0;
  std::unique_ptr<stack_qp::DenseQP> qp, relaxed, box;
  std::vector<std::array<double, 4>> record;  // status, iterations, active, solve_us

  // ProxQP's problems new: the QP, the relaxed QP [a, s] and the torque-box-only QP
  void renew(Eigen::Index nv) {
    qp = std::make_unique<stack_qp::DenseQP>(nv, nv, settings);
    relaxed = std::make_unique<stack_qp::DenseQP>(2 * nv, 3 * nv, settings);
    box = std::make_unique<stack_qp::DenseQP>(nv, nv, settings);
  }

  // _AccelerationQP._solve_relaxed: [a, s], a_lo − s ≤ a ≤ a_hi + s, s ≥ 0, cost + w Σ s
  void solve_relaxed(const Mat & H, const Vec & g, const Mat & M, const Vec & l, const Vec & u,
                     const Vec & lb, const Vec & ub) {
    const Eigen::Index n = H.rows();
    const Mat I = Mat::Identity(n, n);
    Mat H2 = Mat::Zero(2 * n, 2 * n);
    H2.topLeftCorner(n, n) = H, H2.bottomRightCorner(n, n) = I * w_slack_quadratic;
    Vec g2(2 * n);
    g2 << g, Vec::Constant(n, w_slack);
    Mat C2 = Mat::Zero(3 * n, 2 * n);
    C2.block(0, 0, n, n) = M;
    C2.block(n, 0, n, n) = I, C2.block(n, n, n, n) = -I;
    C2.block(2 * n, 0, n, n) = I, C2.block(2 * n, n, n, n) = I;
    const Vec inf = Vec::Constant(n, stack_qp::kInf);
    Vec l2(3 * n), u2(3 * n), lb2(2 * n), ub2(2 * n);
    l2 << l, -inf, lb;
    u2 << u, ub, inf;
    lb2 << -inf, Vec::Zero(n);
    ub2 << inf, inf;
    relaxed->solve(H2, g2, C2, l2, u2, lb2, ub2);
  }
};

void QPStateDeleter::operator()(QPState * p) const { delete p; }

void Law::read_qp(const bp::dict & params) {
  if (!params.has_key("limits") || !params.has_key("qp"))
    raise(g_invalid_argument, std::string("law ") + spec_.name + " needs params['limits'] and "
                                                                 "params['qp']");
  std::unique_ptr<QPState, QPStateDeleter> st(new QPState());
  bp::object lim = params["limits"];
  Vec * fields[] = {&st->bounds.q_min, &st->bounds.q_max, &st->bounds.v_max, &st->bounds.a_max,
                    &st->tau_max};
  const char * names[] = {"q_min", "q_max", "v_max", "a_max", "tau_max"};
  for (int i = 0; i < 5; ++i) {
    fields[i]->resize(nv_);
    read_vector(bp::object(lim[names[i]]).ptr(), *fields[i], names[i]);
  }
  bp::object s = params["qp"];
  st->settings.eps_abs = bp::extract<double>(s["eps_abs"]);
  st->settings.eps_primal_inf = bp::extract<double>(s["eps_primal_inf"]);
  st->settings.rho = bp::extract<double>(s["rho"]);
  st->settings.max_iter = bp::extract<long>(s["max_iter"]);
  st->settings.max_iter_in = bp::extract<long>(s["max_iter_in"]);
  st->w_slack = bp::extract<double>(s["w_slack"]);
  st->w_slack_quadratic = bp::extract<double>(s["w_slack_quadratic"]);
  st->regularisation = bp::extract<double>(s["regularisation"]);
  st->posture_weight = bp::extract<double>(s["posture_weight"]);
  st->active_tol = bp::extract<double>(s["active_tol"]);
  st->torque_rounding = bp::extract<double>(s["torque_rounding"]);
  if (kind_ == Kind::QPInverseDynamics && !posture_)
    raise(g_invalid_argument, "law qp-inverse-dynamics needs params['posture']");
  st->renew(nv_);
  qp_ = std::move(st);
}

bp::object Law::record() const {
  const auto rows = qp_ ? qp_->record.size() : 0;
  double * data;
  bp::object arr = new_matrix(static_cast<Eigen::Index>(rows), 4, &data);
  if (qp_)
    for (const auto & row : qp_->record) data = std::copy(row.begin(), row.end(), data);
  return arr;
}

// QPLaw.reset
void Law::reset_qp() {
  if (!qp_) return;
  qp_->record.clear();
  qp_->renew(nv_);
}

bp::object Law::qp_computed_torque(double t) {
  const Vec & e = joint_error(q_, ref(RQ));
  const Vec a_star = ref(RA) + kd_ * (ref(RV) - v_) + kp_ * e;
  const Mat & M = mass_matrix(q_);
  const Vec n = pinocchio::nonLinearEffects(model_, data_, CRef(q_), CRef(v_));
  return out(qp_torque(t, Mat::Identity(nv_, nv_), -a_star, M, n, a_star));
}

// the posture term's target is q_home (the QP laws' posture: stack.controllers.qp)
bp::object Law::qp_inverse_dynamics(double t) {
  const TaskState st = evaluate(q_, v_);
  const Mat & J = st.J;
  const Vec a_x =
      ref(RDDX) + kd_ * (ref(RDX) - st.dx) + kp_ * task_error(ref(RX), st.x) - st.dJ_v;
  Mat H = J.transpose() * J;
  Mat JJt = J * J.transpose();
  const double mu = stack_qp::task_damping(JJt, rcond_);
  const Mat & M = mass_matrix(q_);
  const Vec n = pinocchio::nonLinearEffects(model_, data_, CRef(q_), CRef(v_));
  if (m_ >= nv_) {  // not redundant
    H.diagonal().array() += std::max(qp_->regularisation * H.trace(), mu);
    const Vec g = -(J.transpose() * a_x);
    return out(qp_torque(t, H, g, M, n, H.partialPivLu().solve(-g)));
  }
  Vec e(nv_);
  pinocchio::difference(model_, q_, q_home_, e);
  const Vec a_posture = kp_n_ * e - kd_n_ * v_;
  const double eps = std::max(qp_->posture_weight * H.trace(), mu);
  H.diagonal().array() += eps;
  const Vec g = -(J.transpose() * a_x) - eps * a_posture;
  JJt.diagonal().array() += eps;
  const Vec a = a_posture + J.transpose() * JJt.partialPivLu().solve(a_x - J * a_posture);
  return out(qp_torque(t, H, g, M, n, a));
}

// LimitFilter.filter (stack.controllers.mpc.filter): a_u = M⁻¹ (u − n), then the QP of cost
// (a − a_u)ᵀ M (a − a_u): H = M, g = −M a_u
bp::object Law::filter(double t, bp::object q, bp::object v, bp::object u) {
  if (kind_ != Kind::MPCFilter)
    raise(g_invalid_argument, std::string("law ") + spec_.name + " is not mpc-filter: call "
                                                                 "compute()");
  if (busy_) raise(g_invalid_argument, "filter re-entered while reading its inputs");
  struct Busy {  // on every exit: not busy
    bool & flag;
    ~Busy() { flag = false; }
  } busy{busy_ = true};
  read_vector(q.ptr(), q_, "q");
  read_vector(v.ptr(), v_, "v");
  read_vector(u.ptr(), u_, "u");
  const Mat & M = mass_matrix(q_);
  const Vec n = pinocchio::nonLinearEffects(model_, data_, CRef(q_), CRef(v_));
  const Vec a = M.partialPivLu().solve(u_ - n);  // as np.linalg.solve: LU, partial pivoting
  const Vec g = -(M * a);
  return out(qp_torque(t, M, g, M, n, a));
}

// _AccelerationQP._torque: τ = M a + n for the QP's solution a (``a`` the cost's minimiser)
Vec Law::qp_torque(double t, const Mat & H, const Vec & g, const Mat & M, const Vec & n,
                   const Vec & a) {
  QPState & s = *qp_;
  Vec a_lo, a_hi;
  s.bounds.acceleration_bounds(q_, v_, dt_, a_lo, a_hi);
  const auto start = std::chrono::steady_clock::now();
  const auto elapsed_us = [&start] {
    return std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start)
        .count();
  };
  Vec tau = M * a + n;
  const Vec & tau_max = s.tau_max;
  const Vec l = -tau_max - n, u = tau_max - n;
  bool feasible = true;
  for (Eigen::Index i = 0; i < nv_; ++i)
    feasible = feasible && a_lo[i] - a[i] <= 0 && a[i] - a_hi[i] <= 0 &&
               std::abs(tau[i]) - tau_max[i] <= s.torque_rounding * std::max(1.0, tau_max[i]);
  if (feasible) {  // (a torque on its bound to rounding: clipped onto it)
    s.record.push_back({0.0, 0.0, 0.0, elapsed_us()});
    return tau.cwiseMax(-tau_max).cwiseMin(tau_max);
  }
  int code = 1;
  stack_qp::DenseQP * solver = s.qp.get();
  if (!s.qp->solve(H, g, M, l, u, a_lo, a_hi)) {  // torque and acceleration bounds in conflict
    s.solve_relaxed(H, g, M, l, u, a_lo, a_hi);
    solver = s.relaxed.get();
    code = 2;
  }
  if (!solver->solved()) {  // ProxQP failed on a QP that has a solution: the torque box
    const Vec inf = Vec::Constant(nv_, stack_qp::kInf);
    s.box->solve(H, g, M, l, u, -inf, inf);
    solver = s.box.get();
    code = 3;
  }
  if (!solver->solved()) {  // and where even that fails, the minimiser's torque clipped
    if (!tau.allFinite())
      raise_control_failed(t, std::string("the QP of ") + spec_.name + " has no solution "
                              "(ProxQP: " + solver->status() + " after " +
                              std::to_string(solver->iterations()) + " iterations)");
    s.record.push_back({4.0, static_cast<double>(solver->iterations()), 0.0, elapsed_us()});
    return tau.cwiseMax(-tau_max).cwiseMin(tau_max);
  }
  const long active = (solver->z().array().abs() > s.active_tol).count();
  s.record.push_back({static_cast<double>(code), static_cast<double>(solver->iterations()),
                      static_cast<double>(active), elapsed_us()});
  // feasible to ProxQP's tolerance: the torque within it of its bound, then clipped
  tau = M * solver->x().head(nv_) + n;
  return tau.cwiseMax(-tau_max).cwiseMin(tau_max);
}

}  // namespace stack_laws
