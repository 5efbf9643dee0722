// The QP laws' pieces for the compiled kernels (qp_laws.cpp), each the twin of a Python function
// that stays the reference: JointBounds::acceleration_bounds (stack.model.limits.acceleration_bounds
// and exact_acceleration_bounds), task_damping (stack.controllers.qp._damping), DenseQP
// (stack.controllers.dense_qp.DenseQP, ProxQP's dense solver through its C++ API, with the same
// settings, warm start and cold retry) and ActiveSetQP (stack.controllers.active_set). DenseQP's
// ProxQP problem is defined in qp.cpp, the one file that includes ProxQP's headers (its solver
// is most of a QP law's build).

#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>

namespace stack_qp {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// numpy's minimum and maximum: NaN if either is NaN
inline double np_min(double a, double b) { return (a != a || b != b) ? kNaN : std::min(a, b); }
inline double np_max(double a, double b) { return (a != a || b != b) ? kNaN : std::max(a, b); }

// The limits the QP keeps (JointLimits.tightened(MARGIN)): position [rad], velocity [rad/s],
// the viability deceleration a_max [rad/s²]
struct JointBounds {
  Vec q_min, q_max, v_max, a_max;

  // (lo, hi) [rad/s²] over the next period dt [s] from (q, v): stack.model.limits.acceleration_bounds
  // (a q of another size than v, nq ≠ nv, has no position limits: the velocity bounds alone)
  void acceleration_bounds(const Vec & q, const Vec & v, double dt, Vec & lo, Vec & hi) const {
    const Eigen::Index n = v.size();
    lo.resize(n), hi.resize(n);
    if (q.size() != n) {
      lo = (-v_max - v) / dt, hi = (v_max - v) / dt;
      return;
    }
    bool far = true;  // every joint far from its position limits: the velocity bounds alone
    for (Eigen::Index i = 0; i < n; ++i) {
      lo[i] = (-v_max[i] - v[i]) / dt, hi[i] = (v_max[i] - v[i]) / dt;
      const double reach = 0.5 * dt * v[i];
      const double room_hi = q_max[i] - q[i] - reach - 0.5 * dt * v_max[i];
      const double room_lo = q[i] - q_min[i] + reach - 0.5 * dt * v_max[i];
      const double brake = v_max[i] * v_max[i] / (2.0 * a_max[i]);
      far = far && room_hi >= brake && room_lo >= brake;
    }
    if (!far)
      for (Eigen::Index i = 0; i < n; ++i) exact(i, q[i], v[i], dt, lo[i], hi[i]);
  }

 private:
  // stack.model.limits.exact_acceleration_bounds for joint i
  void exact(Eigen::Index i, double q, double v, double dt, double & lo, double & hi) const {
    const double qmin = q_min[i], qmax = q_max[i], vmax = v_max[i], amax = a_max[i];
    const double stop = -v / dt;
    const double hi_end = 2.0 * (qmax - q - dt * v) / (dt * dt);
    const double lo_end = 2.0 * (qmin - q - dt * v) / (dt * dt);
    const double room_hi = qmax - q, room_lo = q - qmin;
    const double hi_turn = room_hi > 0 ? -v * v / (2.0 * room_hi) : 0.0;
    const double lo_turn = room_lo > 0 ? v * v / (2.0 * room_lo) : 0.0;
    double pos_hi = (v > 0 && hi_end <= stop) ? np_min(hi_turn, stop) : hi_end;
    double pos_lo = (v < 0 && lo_end >= stop) ? np_max(lo_turn, stop) : lo_end;
    const double vel_hi = (vmax - v) / dt, vel_lo = (-vmax - v) / dt;
    const double dt2 = dt * dt, q_next = q + dt * v;
    const double b_hi = 2.0 * dt * v + amax * dt2;
    const double c_hi = v * v - 2.0 * amax * (qmax - q_next);
    const double disc_hi = b_hi * b_hi - 4.0 * dt2 * c_hi;
    double via_hi = disc_hi >= 0 ? (-b_hi + std::sqrt(np_max(disc_hi, 0.0))) / (2 * dt2) : stop;
    const double b_lo = 2.0 * dt * v - amax * dt2;
    const double c_lo = v * v - 2.0 * amax * (q_next - qmin);
    const double disc_lo = b_lo * b_lo - 4.0 * dt2 * c_lo;
    double via_lo = disc_lo >= 0 ? (-b_lo - std::sqrt(np_max(disc_lo, 0.0))) / (2 * dt2) : stop;
    via_hi = std::isfinite(qmax) ? np_max(via_hi, stop) : kInf;
    via_lo = std::isfinite(qmin) ? np_min(via_lo, stop) : -kInf;
    pos_hi = std::isfinite(qmax) ? pos_hi : kInf;
    pos_lo = std::isfinite(qmin) ? pos_lo : -kInf;
    hi = np_min(np_min(pos_hi, via_hi), vel_hi);
    lo = np_max(np_max(pos_lo, via_lo), vel_lo);
    if (hi < lo) {  // not viable: the position bound wins
      if (hi == pos_hi)
        lo = hi;
      else
        hi = lo;
    }
  }
};

// stack.controllers.qp._damping: μ added near a singular configuration, from J Jᵀ
double task_damping(const Mat & JJt, double rcond);

// ProxQP's settings as stack.controllers.qp sets them
struct QPSettings {
  double eps_abs = 1e-10, eps_primal_inf = 1e-9, rho = 1e-9;
  long max_iter = 200, max_iter_in = 200;
};

// stack.controllers.dense_qp.DenseQP: min ½ xᵀHx + gᵀx s.t. l ≤ C x ≤ u, lb ≤ x ≤ ub (no equality
// rows), set up at its first solve and warm-started from the last after; a failed warm solve
// is retried cold, on a new ProxQP problem (init keeps the failed solve's multipliers and
// proximal parameters, from which a retry failed on QPs a new problem solves)
class DenseQP {
 public:
  DenseQP(Eigen::Index n, Eigen::Index n_in, const QPSettings & s);
  ~DenseQP();

  // true when ProxQP solved it
  bool solve(const Mat & H, const Vec & g, const Mat & C, const Vec & l, const Vec & u,
             const Vec & lb, const Vec & ub);
  bool solved() const;
  const char * status() const;
  long iterations() const;
  const Vec & x() const;
  // multipliers of the rows of C, then of the box
  const Vec & z() const;

 private:
  struct Problem;  // ProxQP's dense QP (qp.cpp)
  std::unique_ptr<Problem> make() const;

  Eigen::Index n_, n_in_;
  QPSettings settings_;
  std::unique_ptr<Problem> qp_;
  bool ready_ = false;
};

// stack.controllers.active_set.solve_with_rows: the same QP (H positive definite, infinite
// bounds no constraint) solved exactly by the dual active-set method of Goldfarb and Idnani,
// eiquadprog's EiquadprogFast (active_set.cpp, the one file that includes its header), its
// one-sided rows in quadprog's order: the finite lower bounds of [C; I], then the upper ones
class ActiveSetQP {
 public:
  ActiveSetQP();
  ~ActiveSetQP();

  // true when solved; false when the constraints have no feasible point
  bool solve(const Mat & H, const Vec & g, const Mat & C, const Vec & l, const Vec & u,
             const Vec & lb, const Vec & ub);
  long iterations() const;
  // the active rows whose multiplier is above tol
  long active(double tol) const;
  const Vec & x() const { return x_; }

 private:
  struct Solver;  // EiquadprogFast
  std::unique_ptr<Solver> solver_;
  Mat CI_, CE_;
  Vec ci0_, ce0_, x_;
};

}  // namespace stack_qp
