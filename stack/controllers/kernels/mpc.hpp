// The mpc law's solve as one call (mpc.cpp; built only with crocoddyl's headers,
// STACK_WITH_CROCODDYL). Its interface sees no crocoddyl type, so module.cpp binds it without
// crocoddyl's headers.
#pragma once

#include "law.hpp"

#include <memory>
#include <vector>

namespace stack_laws {

// what the law tracks at the knots (MPCProblem): joint rows ("track" a state residual), or the
// frame's translation or placement ("track") with the state rows as "posture"
enum class Track { State, Translation, Placement };

class MPCStep {
 public:
  // solver: the law's crocoddyl or mim-solvers solver (Python object); model: its
  // pinocchio.Model; params: "times" (the knots' N+1 offsets [s]), "tau_max" [N·m], "track"
  MPCStep(bp::object solver, bp::object model, bp::dict params);
  ~MPCStep();

  // one solve (MPC._solve from the references on): the knots' references set, the warm start
  // from the kept plan shifted by `shift` [s] (none kept: the cold start), `iters` iterations;
  // (u₀, solve_us, iterations, cost, stop, excess [N·m], step length, finite, speed [rad/s])
  bp::object solve_py(double shift, bp::object x0, bp::object x_refs, bp::object targets,
                      int iters);
  // the reference's sampled rows (MPC.set_preview): times t0 + k·dt [s], q (T, nq), v (T, nv),
  // and in task space the task rows x (T, m) with the task's selection S (m, 3) for a planar
  // task (else None)
  void set_preview(double t0, double dt, bp::object q, bp::object v, bp::object x, bp::object S);
  // solve_py with the knots' references read from the preview at t [s] (MPC._ahead), a planar
  // task's out-of-plane coordinate from `offset` (the frame's position now [m], else None)
  bp::object solve_ahead_py(double t, double shift, bp::object x0, int iters, bp::object offset);
  void forget_plan();     // a new run: the next solve starts cold
  bp::tuple plan() const;   // the kept plan: (xs (N+1, nx), us (N, nu))
  bp::tuple guess() const;  // the last solve's initial guess: (xs, us) as lists of arrays

 private:
  struct Result {
    Vec u0;
    double solve_us, iterations, cost, stop, excess, step_length, speed;
    bool finite;
  };
  Result solve(double shift, const Vec & x0, const Mat & x_refs, const Mat & targets, int iters);
  bp::object result_out(const Result & r) const;
  void set_references(const Mat & x_refs, const Mat & targets);
  void warm_start(double shift, const Vec & x0);
  static bp::object rows_out(const std::vector<Vec> & rows);
  static bp::object vector_out(const Vec & value);

  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace stack_laws
