"""The MPC's optimal-control problem, built from crocoddyl's action models.

One :class:`MPCProblem` per law: a shooting problem of ``horizon`` knots of ``knot_dt`` [s]
(Euler, symplectic: v⁺ = v + dt·a, q⁺ = q ⊕ dt·v⁺), the forward dynamics of the controller's
own model (``DifferentialActionModelFreeFwdDynamics``: a plant mismatch is not in it), full
actuation τ = u. Its models are built once; every solve moves x0 and the references of the
knots (:meth:`MPCProblem.set_references`).

Costs, each integrated over its knot (crocoddyl multiplies a running cost by knot_dt), with
the weights below:

- tracking: joint space ``W_Q ‖q ⊖ q_d‖² + W_V ‖v − v_d‖²`` (``ResidualModelState``); task
  space ``W_X ‖p − p_d‖²`` of the tracked frame's translation (``ResidualModelFrameTranslation``;
  a planar task's out-of-plane coordinate is held where the frame is), or with a ``pose``
  task ``W_X ‖log₆(M_d⁻¹ M)‖²`` of its placement (``ResidualModelFramePlacement``);
- control regularisation about gravity compensation, ``W_U ‖u − g(q)‖²``
  (``ResidualModelControlGrav``);
- state regularisation: task space ``W_POSTURE ‖q ⊖ q_d‖² + W_DAMP ‖v − v_d‖²`` about the
  reference's joint path (its IK, which keeps a redundant arm's self-motion where the
  reference has it); joint space ``W_DAMP ‖v − v_d‖²`` in the tracking term already;
- terminal: the tracking and regularisation terms at the last knot, × ``TERMINAL``.

Limits. The torque limits are the control bounds of every knot (``u_lb``, ``u_ub``: Box-FDDP
keeps them exactly, by clamping in its forward pass). With ``solver="csqp"`` they are
constraints of mim-solvers' CSQP (``ResidualModelControl`` between ±τ_max) and so are the
velocity and position limits (``ResidualModelState`` about the neutral configuration between
the limits): on every knot but the first, whose state is the measured one and cannot move (a
constraint there that the measured state breaks makes every QP infeasible), see
:func:`state_bounds` for the first knots' bounds. With collision pairs (``distance``), each
constrained pair's signed distance ≥ the safety margin is one more CSQP constraint on those
knots (:mod:`.distance`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.model.limits import JointLimits

BOX_SOLVERS = {"fddp": "SolverBoxFDDP", "ddp": "SolverBoxDDP"}  # crocoddyl's, by option
W_Q, W_V = 1e5, 1e1  # joint tracking [1/(rad²·s)], [s/rad²]
W_X = 1e5  # task tracking [1/(m²·s)] (a pose's rotation rows [1/(rad²·s)])
W_U = 1e-2  # control about gravity compensation [1/(N²·m²·s)]
# state regularisation about the reference's joint path: light, as it fights the task where
# the reference's IK is not where the task puts the joints (at 10, 1 the Panda's circles kept
# 5-10 mm of steady error: mpc-panda-circle's last 2 s 5.8 mm, 2.5 mm at 0.1, 0.1)
W_POSTURE, W_DAMP = 1e-1, 1e-1
TERMINAL = 10.0  # the terminal knot's weights, relative to a running knot's (× 1 s)
INTEGRATOR = "euler"  # the knots' integrator: "euler" (symplectic), or RK "two"/"three"/"four"
BIG = 1e6  # stands for an infinite limit in a constraint's bounds (CSQP's ADMM takes no inf)
# the first knots' state bounds widen to the measured state's excess over a limit, shrinking
# to none at knot RELAX [-]; a position's excess counts where it would stop at RECOVERY
# [rad/s²] (see MPCProblem.state_bounds)
RELAX = 5
RECOVERY = 50.0


def _finite(values: np.ndarray) -> np.ndarray:
    return np.clip(values, -BIG, BIG)


class MPCProblem:
    """A crocoddyl shooting problem for ``robot`` (see the module docstring).

    robot : the controller's arm (its model, gravity included).
    task : the TaskSpace tracked (None: joint space).
    limits : the run's JointLimits: τ_max the control bounds, and with CSQP q and v limits.
    horizon : knots N [-]; knot_dt [s]; solver ``"fddp"`` (Box-FDDP), ``"ddp"`` (Box-DDP)
        or ``"csqp"``.
    distance : (geom, pairs, margin): a pinocchio GeometryModel, the (a, b) geometry indices
        of the pairs constrained to d ≥ margin [m] (CSQP only), or None.
    """

    def __init__(self, robot, task, limits: JointLimits, horizon: int, knot_dt: float,
                 solver: str, distance=None):
        import crocoddyl

        self.crocoddyl = crocoddyl
        self.distance = distance if solver == "csqp" else None
        self.distance_residual = None  # the knots' distance residual (with ``distance``)
        self.robot, self.task, self.limits = robot, task, limits
        self.horizon, self.knot_dt, self.solver_name = int(horizon), float(knot_dt), solver
        model = robot.model
        self.nq, self.nv = model.nq, model.nv
        self.state = crocoddyl.StateMultibody(model)
        self.actuation = crocoddyl.ActuationModelFull(self.state)
        self.tau_max = np.asarray(limits.tau_max, dtype=float)
        self.neutral = pin.neutral(model)
        running = [self._knot(i, knot_dt) for i in range(self.horizon)]
        self.times = knot_dt * np.arange(self.horizon + 1)  # knot i at t + times[i] [s]
        terminal = self._knot(self.horizon, 0.0)
        x0 = np.concatenate([robot.home, np.zeros(self.nv)])
        self.models = running + [terminal]
        self._residual_cache: dict[str, list] = {}
        self.problem = crocoddyl.ShootingProblem(x0, running, terminal)
        # one thread: the wheels' OpenMP default spins several per solve, which on a loaded
        # 2-core machine made a 25-knot solve 15 ms instead of 0.3 ms
        if self.distance is None:  # (a problem with the Python distance residual runs on
            self.problem.nthreads = 1  # one thread already, and setting it prints a warning)
        if solver == "csqp":
            import mim_solvers

            self.solver = mim_solvers.SolverCSQP(self.problem)
        else:
            self.solver = getattr(crocoddyl, BOX_SOLVERS[solver])(self.problem)

    # ------------------------------------------------------------------ building
    def _knot(self, i: int, dt: float):
        cr, state, nv = self.crocoddyl, self.state, self.nv
        nu = nv
        costs = cr.CostModelSum(state, nu)
        scale = 1.0 if dt > 0 else TERMINAL
        if self.task is None:
            weights = np.concatenate([np.full(nv, W_Q), np.full(nv, W_V + W_DAMP)])
            track = cr.ResidualModelState(state, np.concatenate([self.neutral, np.zeros(nv)]),
                                          nu)
            costs.addCost("track", cr.CostModelResidual(
                state, cr.ActivationModelWeightedQuad(weights), track), scale)
        else:
            fid = self.task.frame_id
            if self.task.kind == "pose":
                track = cr.ResidualModelFramePlacement(state, fid, pin.SE3.Identity(), nu)
            else:
                track = cr.ResidualModelFrameTranslation(state, fid, np.zeros(3), nu)
            costs.addCost("track", cr.CostModelResidual(state, track), W_X * scale)
            weights = np.concatenate([np.full(nv, W_POSTURE), np.full(nv, W_DAMP)])
            posture = cr.ResidualModelState(state, np.concatenate([self.neutral, np.zeros(nv)]),
                                            nu)
            costs.addCost("posture", cr.CostModelResidual(
                state, cr.ActivationModelWeightedQuad(weights), posture), scale)
        if dt > 0:
            costs.addCost("effort", cr.CostModelResidual(
                state, cr.ResidualModelControlGrav(state, nu)), W_U)
        constraints = self._constraints(i, dt) if self.solver_name == "csqp" else None
        if constraints is None:
            dam = cr.DifferentialActionModelFreeFwdDynamics(state, self.actuation, costs)
        else:
            dam = cr.DifferentialActionModelFreeFwdDynamics(state, self.actuation, costs,
                                                            constraints)
        if INTEGRATOR == "euler":
            knot = cr.IntegratedActionModelEuler(dam, dt)
        else:
            knot = cr.IntegratedActionModelRK(dam, getattr(cr.RKType, INTEGRATOR), dt)
        bound = _finite(self.tau_max)
        dam.u_lb, dam.u_ub = -bound, bound
        knot.u_lb, knot.u_ub = -bound, bound
        return knot

    def _constraints(self, i: int, dt: float):
        cr, state, nv = self.crocoddyl, self.state, self.nv
        manager = cr.ConstraintModelManager(state, nv)
        if dt > 0:
            bound = _finite(self.tau_max)
            manager.addConstraint("torque", cr.ConstraintModelResidual(
                state, cr.ResidualModelControl(state, nv), -bound, bound))
        if i > 0:
            lo, hi = self.state_bounds(i, np.concatenate([self.neutral, np.zeros(nv)]))
            residual = cr.ResidualModelState(state, np.concatenate([self.neutral,
                                                                    np.zeros(nv)]), nv)
            manager.addConstraint("state", cr.ConstraintModelResidual(state, residual, lo, hi))
        if i > 0 and self.distance is not None:
            from stack.controllers.mpc.distance import FAR, residual_class

            geom, pairs, margin = self.distance
            if self.distance_residual is None:  # one model for every knot (each its data)
                self.distance_residual = residual_class()(state, nv, geom, pairs,
                                                          far=margin + FAR)
            residual = self.distance_residual
            manager.addConstraint("distance", cr.ConstraintModelResidual(
                state, residual, np.full(len(pairs), margin), np.full(len(pairs), BIG)))
        return manager

    def state_bounds(self, i: int, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state constraint's bounds at knot ``i`` ≥ 1 from the measured state ``x0``, on
        the residual x ⊖ (neutral, 0): the position and velocity limits, widened at the first
        knots by the measured state's excess over them (a position's: where it would stop
        from its velocity at a deceleration of RECOVERY), the excess shrinking linearly to
        zero at knot RELAX. So a measured state just outside a limit, or too fast to stop
        inside it at once (the plant's integration error, or a start there), still has a
        feasible QP. An nq ≠ nv model (continuous joints) has no position limits."""
        lim, nv = self.limits, self.nv
        share = max(0.0, 1.0 - (i - 1) / RELAX)
        v0 = x0[self.nq:]
        v_hi = lim.v_max + share * np.maximum(0.0, np.abs(v0) - lim.v_max)
        if self.nq == nv:
            q0 = x0[: self.nq]
            stop = v0 * np.abs(v0) / (2.0 * RECOVERY)  # signed stopping distance [rad]
            q_hi = lim.q_max + share * np.maximum(0.0, q0 + np.maximum(stop, 0.0) - lim.q_max)
            q_lo = lim.q_min - share * np.maximum(0.0, lim.q_min - q0 - np.minimum(stop, 0.0))
            q_lo, q_hi = q_lo - self.neutral, q_hi - self.neutral
        else:
            q_lo, q_hi = np.full(nv, -np.inf), np.full(nv, np.inf)
        return _finite(np.concatenate([q_lo, -v_hi])), _finite(np.concatenate([q_hi, v_hi]))

    def locate(self, tau: float) -> tuple[int, float]:
        """(i, f): the knot i whose interval [times[i], times[i+1]) holds ``tau`` [s] and the
        fraction f of it (i ≤ N − 1; past the last knot f > 1 is clipped to 1)."""
        times = self.times
        i = int(np.searchsorted(times, tau + 1e-12, side="right")) - 1
        i = min(max(i, 0), self.horizon - 1)
        f = (tau - times[i]) / (times[i + 1] - times[i])
        return i, float(min(max(f, 0.0), 1.0))

    # ------------------------------------------------------------------ each solve
    def set_state(self, x0: np.ndarray) -> None:
        """The measured state as the problem's x0, and with CSQP the first knots' bounds (and
        the obstacles where the run's geometry holds them now)."""
        self.problem.x0 = x0
        if self.distance_residual is not None:
            self.distance_residual.refresh()
        if self.solver_name == "csqp":
            for i in range(1, min(RELAX, self.horizon) + 1):
                lo, hi = self.state_bounds(i, x0)
                self._manager(i).constraints["state"].constraint.updateBounds(lo, hi)

    def _manager(self, i: int):
        return self.models[i].differential.constraints

    def set_references(self, q_d, v_d, x_d=None) -> None:
        """The references of knots 0…N: joint rows q_d (N+1, nq), v_d (N+1, nv), and in task
        space the task rows x_d (N+1, m) and the frame's current translation for a planar
        task's out-of-plane coordinate (taken from q_d's first row)."""
        x_refs = np.concatenate([q_d, v_d], axis=1)
        if self.task is None:
            for residual, x_ref in zip(self._residuals("track"), x_refs):
                residual.reference = x_ref
            return
        for residual, x_ref in zip(self._residuals("posture"), x_refs):
            residual.reference = x_ref
        for residual, x in zip(self._residuals("track"), self._frame_targets(x_d)):
            residual.reference = x

    def _residuals(self, name: str) -> list:
        """The residual models of cost ``name`` at knots 0…N (looked up once)."""
        found = self._residual_cache.get(name)
        if found is None:
            found = self._residual_cache[name] = [
                knot.differential.costs.costs[name].cost.residual for knot in self.models]
        return found

    def _frame_targets(self, x_d: np.ndarray):
        """The tracked frame's targets at the knots from the task rows x_d (N+1, m)."""
        rows = self.frame_target_rows(x_d)
        if self.task.kind == "pose":
            return [pin.SE3(pin.exp3(x[3:]), x[:3]) for x in rows]
        return rows

    def frame_target_rows(self, x_d: np.ndarray) -> np.ndarray:
        """The tracked frame's targets as rows: (N+1, 3) translations [m], or for a pose
        task (N+1, 6) placements as (translation [m], rotation vector [rad])."""
        task = self.task
        if task.kind in ("pose", "position"):
            return np.asarray(x_d, dtype=float)
        S = task.S  # planar: in-plane from x, out-of-plane where the plane lies
        return x_d @ S + (np.eye(3) - S.T @ S) @ self.plane_offset

    plane_offset = np.zeros(3)  # a planar task's frame position (out-of-plane part used)

    def cold_start(self, x0: np.ndarray) -> tuple[list, list]:
        """The cold start: x0 at every knot, the quasi-static controls (gravity) at x0. (A
        guess from the reference's states and inverse dynamics was tried: on
        mpc-panda-circle's first second it tracked no better, 31 mm against 29 mm RMS.)"""
        xs = [x0.copy() for _ in range(self.horizon + 1)]
        return xs, list(self.problem.quasiStatic(xs[:-1]))
