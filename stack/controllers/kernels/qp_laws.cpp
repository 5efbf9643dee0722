// The QP laws' kernels (stack.controllers.qp: the same QPs, settings and record; the docstring
// there derives them). Their state is the QPState that law.hpp declares without defining;
// ProxQP's solver is behind qp.hpp's DenseQP (qp.cpp), eiquadprog's behind its ActiveSetQP
// (active_set.cpp).

#include "qp.hpp"

#include "collision.hpp"
#include "law.hpp"

#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <boost/python/extract.hpp>

#include <Eigen/LU>

#include <algorithm>
#include <array>
#include <chrono>
#include <map>
#include <utility>

namespace stack_laws {

namespace {
// stack.controllers.avoidance.distance_bound for one pair: d̈_lo [m/s²] at d [m], ḋ [m/s]
// (std::max and std::min pick as Python's max and min do, NaN included)
double distance_bound(double d, double d_dot, double dt, double margin, double a_brake) {
  const double dt2 = dt * dt, s = d_dot;
  const double stop = -s / dt;
  const double room = d - margin;
  const double lo_end = -2.0 * (room + dt * s) / dt2;
  double position = lo_end;
  if (s < 0 && lo_end >= stop)  // the turn within the period: its lowest point at d_s
    position = std::max(room > 0 ? s * s / (2.0 * room) : 0.0, stop);
  const double b = 2.0 * dt * s - a_brake * dt2;
  const double c = s * s - 2.0 * a_brake * (room + dt * s);
  const double disc = b * b - 4.0 * dt2 * c;
  const double braking = disc >= 0 ? (-b - std::sqrt(disc)) / (2.0 * dt2) : stop;
  return std::max(position, std::min(braking, stop));
}
}  // namespace

// a torque law's collision rows (stack.controllers.avoidance.Avoidance on the law's own
// Collision): its compiled rows, the objects they are computed on, the rows of each step
struct CollisionState {
  bp::object rows_obj, data, geom, gdata;  // kept alive: the Collision's
  CollisionRows * rows = nullptr;
  double influence = 0.0, margin = 0.0, a_brake = 0.0;  // d_i [m], d_s [m], a_b [m/s²]
  std::vector<double> counts;  // the rows of each step (Avoidance.counts)
  CollisionRows::Rows out;
  Vec lower;
};

// the QP laws: the limits kept, ProxQP's problems, the per-step record
struct QPState {
  stack_qp::JointBounds bounds;
  stack_qp::QPSettings settings;
  Vec tau_max;
  double w_slack = 0.0, w_slack_quadratic = 0.0, regularisation = 0.0, posture_weight = 0.0,
         active_tol = 0.0, torque_rounding = 0.0;
  std::unique_ptr<stack_qp::DenseQP> qp, relaxed, box;
  stack_qp::ActiveSetQP with_rows;  // the QP with collision rows (stack.controllers.active_set)
  // with collision rows: the relaxed QP's ProxQP problems by size (variables, rows), made once
  // a run
  std::map<std::pair<Eigen::Index, Eigen::Index>, std::unique_ptr<stack_qp::DenseQP>> sized;
  std::unique_ptr<CollisionState> collision;  // null: no collision rows
  std::vector<std::array<double, 4>> record;  // status, iterations, active, solve_us

  // ProxQP's problems new: the QP, the relaxed QP [a, s] and the torque-box-only QP
  void renew(Eigen::Index nv) {
    qp = std::make_unique<stack_qp::DenseQP>(nv, nv, settings);
    relaxed = std::make_unique<stack_qp::DenseQP>(2 * nv, 3 * nv, settings);
    box = std::make_unique<stack_qp::DenseQP>(nv, nv, settings);
    sized.clear();
  }

  // QPLaw._sized_qp
  stack_qp::DenseQP & sized_qp(Eigen::Index n, Eigen::Index n_in) {
    auto & qp = sized[{n, n_in}];
    if (!qp) qp = std::make_unique<stack_qp::DenseQP>(n, n_in, settings);
    return *qp;
  }

  // _AccelerationQP._solve_relaxed (qp_problem.relaxed_problem): [a, s, s_d],
  // a_lo − s ≤ a ≤ a_hi + s, C a + s_d ≥ lower, s, s_d ≥ 0,
  // cost + w Σ(s, s_d) + ½ w_q ‖(s, s_d)‖², the torque rows hard; C with no rows: [a, s] on
  // `relaxed`, else on the sized problem
  stack_qp::DenseQP & solve_relaxed(const Mat & H, const Vec & g, const Mat & M, const Vec & l,
                                    const Vec & u, const Vec & lb, const Vec & ub,
                                    const Mat & C, const Vec & lower) {
    const Eigen::Index n = H.rows(), m = lower.size(), k = n + m;
    const Mat I = Mat::Identity(n, n);
    Mat H2 = Mat::Zero(n + k, n + k);
    H2.topLeftCorner(n, n) = H;
    H2.bottomRightCorner(k, k) = Mat::Identity(k, k) * w_slack_quadratic;
    Vec g2(n + k);
    g2 << g, Vec::Constant(k, w_slack);
    Mat C2 = Mat::Zero(3 * n + m, n + k);
    C2.block(0, 0, n, n) = M;
    C2.block(n, 0, n, n) = I, C2.block(n, n, n, n) = -I;
    C2.block(2 * n, 0, n, n) = I, C2.block(2 * n, n, n, n) = I;
    if (m) C2.block(3 * n, 0, m, n) = C, C2.block(3 * n, 2 * n, m, m) = Mat::Identity(m, m);
    const Vec inf = Vec::Constant(n, stack_qp::kInf);
    Vec l2(3 * n + m), u2(3 * n + m), lb2(n + k), ub2(n + k);
    l2 << l, -inf, lb, lower;
    u2 << u, ub, inf, Vec::Constant(m, stack_qp::kInf);
    lb2 << -inf, Vec::Zero(k);
    ub2 = Vec::Constant(n + k, stack_qp::kInf);
    stack_qp::DenseQP & solver = m ? sized_qp(n + k, 3 * n + m) : *relaxed;
    solver.solve(H2, g2, C2, l2, u2, lb2, ub2);
    return solver;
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
  if (params.has_key("collision")) {  // the collision rows (QPLaw.kernel_params)
    bp::object c = params["collision"];
    auto cs = std::make_unique<CollisionState>();
    cs->rows_obj = c["rows"], cs->data = c["data"], cs->geom = c["geom"], cs->gdata = c["gdata"];
    bp::extract<CollisionRows &> rows(cs->rows_obj);
    if (!rows.check())
      raise(g_invalid_argument, std::string("law ") + spec_.name + ": params['collision']"
                                "['rows'] is not a CollisionRows");
    cs->rows = &rows();
    cs->influence = bp::extract<double>(c["influence"]);
    cs->margin = bp::extract<double>(c["margin"]);
    cs->a_brake = bp::extract<double>(c["a_brake"]);
    st->collision = std::move(cs);
  }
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

bp::object Law::row_counts() const {
  const auto * cs = qp_ ? qp_->collision.get() : nullptr;
  double * data;
  bp::object arr = new_vector(cs ? static_cast<Eigen::Index>(cs->counts.size()) : 0, &data);
  if (cs) std::copy(cs->counts.begin(), cs->counts.end(), data);
  return arr;
}

// QPLaw.reset (and Avoidance.reset)
void Law::reset_qp() {
  if (!qp_) return;
  qp_->record.clear();
  if (qp_->collision) qp_->collision->counts.clear();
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
  // the collision rows C a ≥ lower (Avoidance.acceleration_rows), m of them
  CollisionState * cs = s.collision.get();
  Eigen::Index m = 0;
  if (cs) {
    cs->rows->compute(cs->data, cs->geom, cs->gdata, q_, &v_, cs->influence, cs->out);
    m = static_cast<Eigen::Index>(cs->out.index.size());
    cs->counts.push_back(static_cast<double>(m));
    cs->lower.resize(m);
    for (Eigen::Index r = 0; r < m; ++r)
      cs->lower[r] = distance_bound(cs->out.d[r], cs->out.d_dot[r], dt_, cs->margin,
                                    cs->a_brake) - cs->out.drift[r];
  }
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
  if (feasible && m) feasible = (cs->out.J * a - cs->lower).minCoeff() >= 0;
  if (feasible) {  // (a torque on its bound to rounding: clipped onto it)
    s.record.push_back({0.0, 0.0, 0.0, elapsed_us()});
    return tau.cwiseMax(-tau_max).cwiseMin(tau_max);
  }
  stack_qp::DenseQP * solver = s.qp.get();
  if (m) {  // the torque rows and the collision rows as one block, C a ∈ [l, u], solved exactly
    // by the active-set method (stack.controllers.active_set says why)
    const Eigen::Index rows = nv_ + m;
    Mat C(rows, nv_);
    C << M, cs->out.J;
    Vec cl(rows), cu(rows);
    cl << l, cs->lower;
    cu << u, Vec::Constant(m, stack_qp::kInf);
    stack_qp::ActiveSetQP & exact = s.with_rows;
    if (exact.solve(H, g, C, cl, cu, a_lo, a_hi) && exact.x().allFinite()) {
      s.record.push_back({1.0, static_cast<double>(exact.iterations()),
                          static_cast<double>(exact.active(s.active_tol)), elapsed_us()});
      tau = M * exact.x() + n;
      return tau.cwiseMax(-tau_max).cwiseMin(tau_max);
    }
  }
  int code = 1;
  if (m || !s.qp->solve(H, g, M, l, u, a_lo, a_hi)) {
    // torque, acceleration (and collision) bounds in conflict
    solver = m ? &s.solve_relaxed(H, g, M, l, u, a_lo, a_hi, cs->out.J, cs->lower)
               : &s.solve_relaxed(H, g, M, l, u, a_lo, a_hi, Mat(0, nv_), Vec(0));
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
