// The mpc law's solve (stack.controllers.mpc.law: MPC._solve and _warm_start, which stay the
// reference; tests/test_kernels.py holds the two to 1e-9 along closed-loop runs), in one call:
// the knots' references set, x0, the warm start shifted from the plan it keeps, crocoddyl's
// or mim-solvers' solve, and the plan's checks. Only with crocoddyl's headers at build time
// (STACK_WITH_CROCODDYL, CMakeLists.txt): the solver is the law's own Python object, taken by
// reference through boost.python (crocoddyl's bindings share its registry), so the kernel runs
// only with the crocoddyl it was compiled against (CROCODDYL_VERSION; kernels/__init__.py).

#include "mpc.hpp"

#include <pinocchio/spatial/explog.hpp>

#include <crocoddyl/core/costs/cost-sum.hpp>
#include <crocoddyl/core/integ-action-base.hpp>
#include <crocoddyl/core/optctrl/shooting.hpp>
#include <crocoddyl/core/solver-base.hpp>
#include <crocoddyl/multibody/actions/free-fwddyn.hpp>
#include <crocoddyl/multibody/residuals/frame-placement.hpp>
#include <crocoddyl/multibody/residuals/frame-translation.hpp>
#include <crocoddyl/multibody/residuals/state.hpp>

#include <boost/python/extract.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>

namespace stack_laws {

namespace cr = crocoddyl;

namespace {

// the residual of cost `name` at one knot (MPCProblem._residuals)
std::shared_ptr<cr::ResidualModelAbstract> residual_of(
    const std::shared_ptr<cr::ActionModelAbstract> & knot, const std::string & name) {
  auto integrated = std::dynamic_pointer_cast<cr::IntegratedActionModelAbstract>(knot);
  if (!integrated) raise(g_invalid_argument, "mpc kernel: a knot is not an integrated model");
  auto free = std::dynamic_pointer_cast<cr::DifferentialActionModelFreeFwdDynamics>(
      integrated->get_differential());
  if (!free) raise(g_invalid_argument, "mpc kernel: a knot is not free forward dynamics");
  const auto & costs = free->get_costs()->get_costs();
  const auto it = costs.find(name);
  if (it == costs.end()) raise(g_invalid_argument, "mpc kernel: a knot has no cost " + name);
  return it->second->cost->get_residual();
}

template <class Residual>
std::shared_ptr<Residual> as(const std::shared_ptr<cr::ResidualModelAbstract> & r,
                             const std::string & what) {
  auto out = std::dynamic_pointer_cast<Residual>(r);
  if (!out) raise(g_invalid_argument, "mpc kernel: the " + what + " residual is not the kind "
                                      "the law builds");
  return out;
}

}  // namespace

struct MPCStep::Impl {
  bp::object solver_obj;  // keeps the Python solver (and so `solver`) alive
  cr::SolverAbstract & solver;
  bp::object model_obj;
  const Model & model;
  std::shared_ptr<cr::ShootingProblem> problem;
  Eigen::Index nq, nv, nx, nu, N;
  Vec times, tau_max;
  Track track;
  std::vector<std::shared_ptr<cr::ResidualModelState>> state_refs;  // "track" (joint) or "posture"
  std::vector<std::shared_ptr<cr::ResidualModelFrameTranslation>> translation_refs;
  std::vector<std::shared_ptr<cr::ResidualModelFramePlacement>> placement_refs;
  std::vector<Vec> plan_xs, plan_us, guess_xs, guess_us;  // the plan kept; the last guess
  bool has_plan = false;
  // the preview (set_preview): its rows, start and period; a planar task's S (else empty)
  Mat preview_q, preview_v, preview_x, S;
  double preview_t0 = 0.0, preview_dt = 1.0;
  bool has_preview = false;

  Impl(bp::object s, bp::object m)
      : solver_obj(s),
        solver(bp::extract<cr::SolverAbstract &>(s)()),
        model_obj(m),
        model(bp::extract<const Model &>(m)()),
        problem(solver.get_problem()) {}
};

MPCStep::MPCStep(bp::object solver, bp::object model, bp::dict params)
    : impl_(new Impl(solver, model)) {
  Impl & m = *impl_;
  m.nq = m.model.nq, m.nv = m.model.nv, m.nx = m.nq + m.nv;
  m.N = static_cast<Eigen::Index>(m.problem->get_T());
  m.nu = m.N ? static_cast<Eigen::Index>(m.problem->get_runningModels()[0]->get_nu()) : 0;
  m.times.resize(m.N + 1);
  read_vector(bp::object(params["times"]).ptr(), m.times, "times");
  m.tau_max.resize(m.nu);
  read_vector(bp::object(params["tau_max"]).ptr(), m.tau_max, "tau_max");
  const std::string track = bp::extract<std::string>(params["track"]);
  if (track == "state")
    m.track = Track::State;
  else if (track == "translation")
    m.track = Track::Translation;
  else if (track == "placement")
    m.track = Track::Placement;
  else
    raise(g_invalid_argument, "mpc kernel: unknown track " + track +
                                  "; valid: state, translation, placement");
  for (Eigen::Index i = 0; i <= m.N; ++i) {
    const auto & knot = i < m.N ? m.problem->get_runningModels()[i]
                                : m.problem->get_terminalModel();
    if (m.track == Track::State) {
      m.state_refs.push_back(as<cr::ResidualModelState>(residual_of(knot, "track"), "track"));
      continue;
    }
    m.state_refs.push_back(
        as<cr::ResidualModelState>(residual_of(knot, "posture"), "posture"));
    if (m.track == Track::Translation)
      m.translation_refs.push_back(
          as<cr::ResidualModelFrameTranslation>(residual_of(knot, "track"), "track"));
    else
      m.placement_refs.push_back(
          as<cr::ResidualModelFramePlacement>(residual_of(knot, "track"), "track"));
  }
}

MPCStep::~MPCStep() = default;

void MPCStep::forget_plan() { impl_->has_plan = false; }

// MPCProblem.set_references: the state rows (q_d, v_d) of every knot, and in task space the
// frame's targets: (N+1, 3) translations, or (N+1, 6) placements as (p, rotation vector)
void MPCStep::set_references(const Mat & x_refs, const Mat & targets) {
  Impl & m = *impl_;
  for (Eigen::Index i = 0; i <= m.N; ++i) m.state_refs[i]->set_reference(x_refs.row(i).transpose());
  if (m.track == Track::Translation)
    for (Eigen::Index i = 0; i <= m.N; ++i)
      m.translation_refs[i]->set_reference(targets.row(i).head<3>().transpose());
  else if (m.track == Track::Placement)
    for (Eigen::Index i = 0; i <= m.N; ++i) {
      const Eigen::Vector3d p = targets.row(i).head<3>().transpose();
      const Eigen::Vector3d r = targets.row(i).tail<3>().transpose();
      m.placement_refs[i]->set_reference(pinocchio::SE3(pinocchio::exp3(r), p));
    }
}

// MPC._warm_start: the kept plan shifted by `shift` [s] (the time since its solve), knot by
// knot, interpolated between knots, the last knot repeated, x0 first; none kept: the cold
// start (MPCProblem.cold_start: x0 at every knot, the quasi-static controls there)
void MPCStep::warm_start(double shift, const Vec & x0) {
  Impl & m = *impl_;
  const Eigen::Index N = m.N;
  m.guess_xs.assign(N + 1, x0);
  if (!m.has_plan) {
    m.guess_us.assign(N, Vec::Zero(m.nu));
    m.problem->quasiStatic(m.guess_us, std::vector<Vec>(m.guess_xs.begin(), m.guess_xs.end() - 1));
    return;
  }
  const Vec & t = m.times;
  std::vector<Eigen::Index> j(N + 1);
  std::vector<double> f(N + 1);
  for (Eigen::Index i = 0; i <= N; ++i) {
    const double s = shift + t[i];
    // np.searchsorted(times, s + 1e-12, side="right") - 1, clipped to [0, N - 1]
    Eigen::Index k = std::upper_bound(t.data(), t.data() + N + 1, s + 1e-12) - t.data() - 1;
    k = std::min(std::max<Eigen::Index>(k, 0), N - 1);
    double g = std::min(std::max((s - t[k]) / (t[k + 1] - t[k]), 0.0), 1.0);
    if (s >= t[N]) k = N, g = 0.0;  // past the plan's end: its last knot, its last control
    j[i] = k, f[i] = g;
  }
  const auto & xs = m.plan_xs;
  for (Eigen::Index i = 1; i <= N; ++i) {
    const Eigen::Index a = j[i], hi = std::min(a + 1, N);
    const bool exact = f[i] <= 1e-9 || a >= N;
    if (m.nq == m.nv) {
      const double w = exact ? 0.0 : f[i];
      m.guess_xs[i] = xs[a] * (1.0 - w) + xs[hi] * w;
    } else if (exact) {
      m.guess_xs[i] = xs[a];
    } else {
      const double g = f[i];
      const Vec q_a = xs[a].head(m.nq), q_b = xs[a + 1].head(m.nq);
      Vec q(m.nq);
      interpolate_configuration(m.model, q_a, q_b, g, q);
      m.guess_xs[i].head(m.nq) = q;
      m.guess_xs[i].tail(m.nv) = xs[a].tail(m.nv) * (1 - g) + xs[a + 1].tail(m.nv) * g;
    }
  }
  m.guess_us.resize(N);
  for (Eigen::Index i = 0; i < N; ++i) {
    const Eigen::Index k = std::min(j[i], N - 1);
    const double w = (f[i] > 1e-9 && k + 1 < N) ? f[i] : 0.0;
    m.guess_us[i] = m.plan_us[k] * (1.0 - w) + m.plan_us[std::min(k + 1, N - 1)] * w;
  }
}

MPCStep::Result MPCStep::solve(double shift, const Vec & x0, const Mat & x_refs,
                               const Mat & targets, int iters) {
  Impl & m = *impl_;  // (x0 is the problem's already: MPCProblem.set_state, in Python)
  set_references(x_refs, targets);
  warm_start(shift, x0);
  const auto start = std::chrono::steady_clock::now();
  m.solver.solve(m.guess_xs, m.guess_us, static_cast<std::size_t>(iters), false);
  Result r;
  r.solve_us =
      std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
  const auto & xs = m.solver.get_xs();
  const auto & us = m.solver.get_us();
  r.finite = true;
  r.speed = 0.0;
  r.excess = 0.0;  // how far the controls leave ±τ_max [N·m] (SolverRecord.solve, Box-FDDP)
  for (const auto & x : xs) {
    r.finite = r.finite && x.allFinite();
    r.speed = std::max(r.speed, x.tail(m.nv).norm());
  }
  for (const auto & u : us) {
    r.finite = r.finite && u.allFinite();
    r.excess = std::max(r.excess, (u.cwiseAbs() - m.tau_max).maxCoeff());
  }
  r.iterations = static_cast<double>(m.solver.get_iter());
  r.cost = m.solver.get_cost();
  r.stop = m.solver.get_stop();
  r.step_length = m.solver.get_steplength();
  r.u0 = us.empty() ? Vec() : us[0];
  m.plan_xs.assign(xs.begin(), xs.end());
  m.plan_us.assign(us.begin(), us.end());
  m.has_plan = r.finite;
  return r;
}

bp::object MPCStep::solve_py(double shift, bp::object x0, bp::object x_refs, bp::object targets,
                             int iters) {
  Impl & m = *impl_;
  Vec x(m.nx);
  read_vector(x0.ptr(), x, "x0");
  const Mat refs = to_matrix(x_refs, m.N + 1, m.nx, "x_refs");
  const Eigen::Index cols =
      m.track == Track::Placement ? 6 : (m.track == Track::Translation ? 3 : 0);
  const Mat goal = cols ? to_matrix(targets, m.N + 1, cols, "targets") : Mat();
  return result_out(solve(shift, x, refs, goal, iters));
}

bp::object MPCStep::result_out(const Result & r) const {
  return bp::make_tuple(vector_out(r.u0), r.solve_us, r.iterations, r.cost, r.stop, r.excess,
                        r.step_length, r.finite, r.speed);
}

void MPCStep::set_preview(double t0, double dt, bp::object q, bp::object v, bp::object x,
                          bp::object S) {
  Impl & m = *impl_;
  const auto rows = static_cast<Eigen::Index>(bp::len(q));
  if (rows < 1) raise(g_invalid_argument, "mpc kernel: a preview needs at least one row");
  m.preview_q = to_matrix(q, rows, m.nq, "preview q");
  m.preview_v = to_matrix(v, rows, m.nv, "preview v");
  if (m.track != Track::State) {
    if (x.is_none()) raise(g_invalid_argument, "mpc kernel: a task-space preview needs x");
    const auto cols = static_cast<Eigen::Index>(bp::len(x[0]));
    m.preview_x = to_matrix(x, rows, cols, "preview x");
    m.S = S.is_none() ? Mat() : to_matrix(S, cols, 3, "S");
  }
  m.preview_t0 = t0, m.preview_dt = dt, m.has_preview = true;
}

// MPC._ahead on the preview: row k + w of it at each knot's time t + times[i], interpolated
// linearly between rows and held at the last (q normalised where nq ≠ nv); then
// MPCProblem.frame_target_rows (a planar task's rows x S + (I − SᵀS) offset)
bp::object MPCStep::solve_ahead_py(double t, double shift, bp::object x0, int iters,
                                   bp::object offset) {
  Impl & m = *impl_;
  if (!m.has_preview) raise(g_invalid_argument, "mpc kernel: solve_ahead before set_preview");
  Vec x(m.nx);
  read_vector(x0.ptr(), x, "x0");
  const Eigen::Index n = m.N + 1, last = m.preview_q.rows() - 1;
  const Eigen::Index m_cols = m.track == Track::State ? 0 : m.preview_x.cols();
  Mat refs(n, m.nx), task(n, m_cols);
  for (Eigen::Index i = 0; i < n; ++i) {
    double index = (t - m.preview_t0 + m.times[i]) / m.preview_dt;
    index = std::min(std::max(index, 0.0), static_cast<double>(last));
    const Eigen::Index lo = std::min(static_cast<Eigen::Index>(std::floor(index + 1e-9)), last);
    const Eigen::Index hi = std::min(lo + 1, last);
    const double w = std::min(std::max(index - static_cast<double>(lo), 0.0), 1.0);
    const auto at = [&](const Mat & values) -> Vec {
      return values.row(lo).transpose() * (1.0 - w) + values.row(hi).transpose() * w;
    };
    Vec q = at(m.preview_q);
    if (m.nq != m.nv) normalize_configuration(m.model, q);
    refs.row(i).head(m.nq) = q.transpose();
    refs.row(i).tail(m.nv) = at(m.preview_v).transpose();
    if (m_cols) task.row(i) = at(m.preview_x).transpose();
  }
  Mat targets;
  if (m.track == Track::Placement || (m.track == Track::Translation && m.S.size() == 0)) {
    targets = task;
  } else if (m.track == Track::Translation) {  // planar
    Vec c(3);
    read_vector(offset.ptr(), c, "offset");
    const Eigen::Vector3d out_of_plane = (Eigen::Matrix3d::Identity() - m.S.transpose() * m.S) * c;
    targets = task * m.S;
    targets.rowwise() += out_of_plane.transpose();
  }
  return result_out(solve(shift, x, refs, targets, iters));
}

bp::tuple MPCStep::plan() const {
  return bp::make_tuple(rows_out(impl_->plan_xs), rows_out(impl_->plan_us));
}

bp::tuple MPCStep::guess() const {
  bp::list xs, us;
  for (const auto & x : impl_->guess_xs) xs.append(vector_out(x));
  for (const auto & u : impl_->guess_us) us.append(vector_out(u));
  return bp::make_tuple(xs, us);
}

bp::object MPCStep::rows_out(const std::vector<Vec> & rows) {
  const auto n = static_cast<Eigen::Index>(rows.size());
  const Eigen::Index cols = n ? rows[0].size() : 0;
  double * data;
  bp::object arr = new_matrix(n, cols, &data);
  for (const auto & row : rows) data = std::copy(row.data(), row.data() + cols, data);
  return arr;
}

bp::object MPCStep::vector_out(const Vec & value) {
  double * data;
  bp::object arr = new_vector(value.size(), &data);
  VecMap(data, value.size()) = value;
  return arr;
}

}  // namespace stack_laws
