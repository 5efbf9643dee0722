"""The optimal-control problem behind ``--trajectory optimal``, on crocoddyl and mim-solvers.

One shooting problem over the whole motion, of ``knots`` intervals of dt = T/knots [s] each,
the controls held over each interval and the dynamics integrated by RK4
(``IntegratedActionModelRK``, ``RKType.four``: the dense resampling integrates the same held
controls finely, so the knots and the samples agree to RK4's error), forward dynamics of the
arm's model (``DifferentialActionModelFreeFwdDynamics``), full actuation τ = u, one thread.
The start is x0 = (w_0, 0), at rest on the first waypoint.

Objective (each running term integrated over its interval, crocoddyl multiplying it by dt),
scaled by W_E = nv / Σ τ_b² so that it is of order one:

- energy ∫ τᵀτ dt (``ResidualModelControl``);
- regularisation ∫ C_V ‖v‖² dt (``ResidualModelState`` on v only): the energy alone leaves a
  light wrist free to swing at its velocity limit for nearly nothing;
- in the first stage only, the waypoints as point costs W_WAYPOINT ‖q_k − w_i‖² at their knots
  (the last with v too: at rest), and the position and velocity limits as quadratic barriers
  (``ActivationModelQuadraticBarrier``, weight W_BARRIER), zero inside them.

Two stages, both from crocoddyl's and mim-solvers' own solvers (no hand-written derivative):

1. Box-FDDP (``SolverBoxFDDP``) with the torque bounds τ_b = (1 − margin) τ_max as control
   bounds and the costs above: fast, used for every duration the search tries;
2. CSQP (mim-solvers ``SolverCSQP``) from stage 1's solution, at the chosen duration only, with
   hard constraints: |u| ≤ τ_b (``ResidualModelControl``), the position limits and
   |v| ≤ (1 − V_MARGIN) v_max on every knot but the first (``ResidualModelState`` about
   (0, 0), an nq = nv arm), and the waypoints as equalities q_k = w_i, the last knot at rest.
   Its objective is multiplied by HARD_SCALE (its ADMM's penalty ρ is absolute: at scale one
   the QPs did not converge in QP_ITERS and the energies found were 5–30 % higher). It runs in
   rounds of CSQP_ITERS iterations, each from the last iterate, until its dynamics gaps are
   below GAP_TOL and its constraints within CONSTRAINT_TOL (its ADMM's, inexact by design),
   at most CSQP_ROUNDS; its KKT criterion is reported, not required (it stalls near 1e-2).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from stack.model.optimal_control import solvers

C_V = 10.0  # velocity regularisation [N²·m²·s²/rad²] beside the energy [N²·m²]
W_WAYPOINT = 1e5  # stage 1: waypoint cost, per unit of the scaled objective [1/rad²]
W_BARRIER = 1e3  # stage 1: limit barriers [1/rad², s²/rad²]
V_MARGIN = 0.01  # velocity limits held back on the knots [-] (the samples between them)
HARD_SCALE = 100.0  # stage 2's objective × this: CSQP's ADMM (its ρ absolute) needs it
BIG = 1e6  # an infinite limit in a constraint's bounds (CSQP's ADMM takes no inf)
FDDP_ITERS, CSQP_ITERS, CSQP_ROUNDS, QP_ITERS = 300, 10, 8, 1000
GAP_TOL, CONSTRAINT_TOL = 1e-6, 1e-4  # CSQP accepted [rad, rad/s, N·m]


@dataclass
class Solve:
    """One solve's outcome: knot states xs (N+1, 2nv), controls us (N, nv), the energy
    Σ ‖u_k‖² dt [N²·m²·s], the largest waypoint error [rad], iterations, seconds, whether it
    converged (stage 1: crocoddyl's criterion; stage 2: gaps and constraints within tolerance)
    and, for CSQP, its gaps, constraint violation and KKT criterion."""

    duration: float
    xs: np.ndarray
    us: np.ndarray
    energy: float
    waypoint_error: float
    iterations: int
    seconds: float
    converged: bool
    gaps: float = 0.0
    constraint_violation: float = 0.0
    kkt: float = float("nan")


class OptimalProblem:
    """The problem for ``model`` through waypoints ``w`` (n, nv) [rad] reached at the knots
    ``knots`` (n,), 0 first and ``n_knots`` last, under ``limits`` (JointLimits) with the
    torques held back by ``margin``. :meth:`solve` for one duration T [s]."""

    def __init__(self, model, w: np.ndarray, knots: np.ndarray, n_knots: int, limits,
                 margin: float):
        self.crocoddyl, self.mim_solvers = solvers()
        cr = self.crocoddyl
        self.model, self.w, self.N = model, np.asarray(w, float), int(n_knots)
        self.knots = {int(k): i for i, k in enumerate(knots) if k > 0}
        self.nv = nv = model.nv
        self.state = cr.StateMultibody(model)
        self.actuation = cr.ActuationModelFull(self.state)
        self.tau_b = (1.0 - margin) * np.asarray(limits.tau_max, float)
        if not np.all(np.isfinite(self.tau_b)):
            self.tau_b = np.where(np.isfinite(self.tau_b), self.tau_b, BIG)
        self.scale = nv / float(np.sum(np.minimum(self.tau_b, 1e4) ** 2))  # W_E
        v_lim = (1.0 - V_MARGIN) * np.asarray(limits.v_max, float)
        self.lo = np.clip(np.r_[limits.q_min, -v_lim], -BIG, BIG)
        self.hi = np.clip(np.r_[limits.q_max, v_lim], -BIG, BIG)
        self.x0 = np.r_[self.w[0], np.zeros(nv)]

    # ------------------------------------------------------------------ building
    def _knot(self, k: int, dt: float, constrained: bool):
        cr, state, nv = self.crocoddyl, self.state, self.nv
        costs = cr.CostModelSum(state, nv)
        zero = np.zeros(2 * nv)
        scale = self.scale * (HARD_SCALE if constrained else 1.0)
        if dt > 0:
            costs.addCost("energy", cr.CostModelResidual(
                state, cr.ResidualModelControl(state, nv)), 2.0 * scale)
            costs.addCost("regularisation", cr.CostModelResidual(
                state, cr.ActivationModelWeightedQuad(np.r_[np.zeros(nv), np.full(nv, C_V)]),
                cr.ResidualModelState(state, zero, nv)), 2.0 * scale)
        point = 1.0 / dt if dt > 0 else 1.0  # a cost at one knot, not over its interval
        lo, hi = self.lo.copy(), self.hi.copy()
        i = self.knots.get(k)
        if i is not None:
            lo[:nv] = hi[:nv] = self.w[i]
            if k == self.N:
                lo[nv:] = hi[nv:] = 0.0
        if not constrained:
            if i is not None:
                weights = np.r_[np.ones(nv), np.full(nv, float(k == self.N))]
                costs.addCost("waypoint", cr.CostModelResidual(
                    state, cr.ActivationModelWeightedQuad(weights),
                    cr.ResidualModelState(state, np.r_[self.w[i], np.zeros(nv)], nv)),
                    W_WAYPOINT * point)
            if k > 0:
                costs.addCost("limits", cr.CostModelResidual(
                    state, cr.ActivationModelQuadraticBarrier(cr.ActivationBounds(self.lo,
                                                                                  self.hi)),
                    cr.ResidualModelState(state, zero, nv)), W_BARRIER * point)
            dam = cr.DifferentialActionModelFreeFwdDynamics(state, self.actuation, costs)
        else:
            manager = cr.ConstraintModelManager(state, nv)
            if dt > 0:
                manager.addConstraint("torque", cr.ConstraintModelResidual(
                    state, cr.ResidualModelControl(state, nv), -self.tau_b, self.tau_b))
            if k > 0:
                manager.addConstraint("state", cr.ConstraintModelResidual(
                    state, cr.ResidualModelState(state, zero, nv), lo, hi))
            dam = cr.DifferentialActionModelFreeFwdDynamics(state, self.actuation, costs,
                                                            manager)
        knot = cr.IntegratedActionModelRK(dam, cr.RKType.four, dt)
        knot.u_lb, knot.u_ub = -self.tau_b, self.tau_b
        return knot

    def _problem(self, T: float, constrained: bool):
        dt = T / self.N
        running = [self._knot(k, dt, constrained) for k in range(self.N)]
        problem = self.crocoddyl.ShootingProblem(self.x0, running,
                                                 self._knot(self.N, 0.0, constrained))
        problem.nthreads = 1  # the wheels' OpenMP default is slower on a shared machine
        return problem

    # ------------------------------------------------------------------ solving
    def _outcome(self, T, solver, seconds, converged, **extra) -> Solve:
        xs, us = np.array(solver.xs), np.array(solver.us)
        error = max(float(np.max(np.abs(xs[k, :self.nv] - self.w[i])))
                    for k, i in self.knots.items())
        return Solve(T, xs, us, float(np.sum(us ** 2) * T / self.N), error,
                     int(solver.iter), seconds, bool(converged), **extra)

    def solve_soft(self, T: float, xs, us) -> Solve:
        """Stage 1 at duration T [s] from the guess xs (N+1, 2nv), us (N, nv)."""
        solver = self.crocoddyl.SolverBoxFDDP(self._problem(T, constrained=False))
        start = time.perf_counter()
        converged = solver.solve([np.asarray(x, float) for x in xs],
                                 [np.clip(u, -self.tau_b, self.tau_b) for u in us],
                                 FDDP_ITERS, False)
        return self._outcome(T, solver, time.perf_counter() - start, converged)

    def solve_hard(self, soft: Solve) -> Solve:
        """Stage 2 from stage 1's solution ``soft``, at its duration."""
        solver = self.mim_solvers.SolverCSQP(self._problem(soft.duration, constrained=True))
        solver.max_qp_iters = QP_ITERS
        solver.termination_tolerance = 1e-4
        start, iterations = time.perf_counter(), 0
        xs, us = list(soft.xs), list(soft.us)
        for _ in range(CSQP_ROUNDS):  # (a round restarts from the last iterate)
            solver.solve(xs, us, CSQP_ITERS, False)
            iterations += int(solver.iter)
            gaps, violation = float(solver.gap_norm), float(solver.constraint_norm)
            converged = gaps <= GAP_TOL and violation <= CONSTRAINT_TOL
            if converged:
                break
            xs, us = list(solver.xs), list(solver.us)
        out = self._outcome(soft.duration, solver, time.perf_counter() - start, converged,
                            gaps=gaps, constraint_violation=violation, kkt=float(solver.KKT))
        out.iterations = iterations
        return out


def time_scaled(solve: Solve, T: float) -> tuple[np.ndarray, np.ndarray]:
    """A guess at duration T [s] from a solve at another: the same knots' configurations,
    velocities scaled by T_old/T, the same controls (gravity dominates them at rest)."""
    xs = solve.xs.copy()
    nv = solve.us.shape[1]
    xs[:, nv:] *= solve.duration / T
    return xs, solve.us.copy()
