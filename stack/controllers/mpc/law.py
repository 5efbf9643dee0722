"""``mpc``: nonlinear model predictive control on crocoddyl, by real-time iteration.

Every ``every`` control periods the law solves the problem of :mod:`.problem` from the
measured state x = (q, v): the reference's samples at t + i·knot_dt, i = 0…N (its preview,
:meth:`MPC.set_preview`; without one the sample at t is held over the horizon), warm-started
from the previous solution shifted by the time since it (knot by knot, interpolated between
knots; the last knot repeated), ``iters`` iterations of Box-FDDP (default) or CSQP
(``solver="csqp"``, with the velocity and position limits as constraints). The command is the
plan's first control u₀; between solves it is the plan at the time τ since the solve with the
solver's Riccati feedback, u = u_i − K_i (x ⊖ x̂(τ)), x̂ the plan's state interpolated at τ
(knot i = ⌊τ/knot_dt⌋, ``locate``; the plan's last control held past its end, and a
``follow``-ed live reference read at the knots' times instead of the preview). The command
is clipped to ±τ_max (Box-FDDP's u₀ is inside already; CSQP's within its tolerance; the
feedback term may leave them), then passes the limit filter (:mod:`.filter`, ``filter="qp"``,
the default): the torque nearest it in the inertia metric that keeps the torque, velocity and
position limits at the next control step, as the QP laws keep them.

Collision pairs (a run's ``collision``, :class:`~stack.collision.distance.Collision`): the
limit filter keeps every pair apart at each control step with the QP laws' acceleration rows
(:mod:`stack.controllers.avoidance`), and with CSQP the plan constrains d ≥ d_s at every knot
for the pairs the reference's path brings near (:mod:`.distance`; chosen at the first solve,
from the preview's joint rows, or the measured q without one). Box-FDDP's plan has no state
constraints: there the filter alone keeps them.

A solve whose plan is not finite, or whose state leaves the runner's velocity bound, raises
:class:`~stack.errors.ControlFailed`: the run stops there and keeps its log. The record of
every step is :class:`~stack.controllers.mpc.record.SolverRecord`'s.

Backends. With the compiled kernels built against the running crocoddyl
(:func:`stack.controllers.kernels.mpc_step_unavailable`), a solve from the references on (the
knots' references, the warm start's shift, the solve, the plan's checks) is one C++ call
(``kernels/mpc.cpp``), and the limit filter's QP another (:mod:`.filter`): the same
arithmetic, held to this body by ``tests/test_kernels.py``. ``make_controller(...,
backend="python")`` runs every part in Python; :attr:`MPC.compiled_parts` says which are not.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pinocchio as pin

from stack.controllers.base import Controller
from stack.controllers.mpc.filter import LimitFilter
from stack.controllers.mpc.options import SOLVERS, defaults_for, validate
from stack.controllers.mpc.record import SolverRecord
from stack.errors import ControlFailed
from stack.model.limits import JointLimits
from stack.reference import Reference

STATE_BOUND = 1e3  # [rad/s]: a plan whose velocity norm passes this has diverged
# the first solve of a run starts cold: it iterates to convergence (at most this many), as a
# real-time loop would before it starts; every later one does ``iters``
FIRST_ITERS = 100
CSQP_TOLERANCE = 1e-4  # CSQP's KKT termination tolerance (its ADMM's eps_abs, eps_rel: 1e-4)
# ADMM iterations per SQP iteration (mim-solvers' default: 1000, up to 60 ms a Panda solve).
# The limit filter keeps the limits whatever the QP's convergence; on mpc-panda-circle (10 s,
# measured with the filter's first, torque metric) 50 and 20 tracked alike (9.4, 9.8 mm)
CSQP_QP_ITERS = 50
# the share of each position range and velocity limit CSQP's constraints keep in reserve, for
# what the plan's 10 ms Euler knots do not see of the plant: without it the filter has more to
# cut (mpc-panda-circle's first 4 s with the torque-metric filter: 51 mm RMS at 0, 9 mm at 3 %)
MARGIN = 0.03


class MPC(Controller):
    """Model predictive control on crocoddyl (see the module docstring), joint or task space.

    horizon : knots N [-]; knot_dt : their length [s] (None: the arm's defaults,
        :data:`~stack.controllers.mpc.options.DEFAULTS`).
    solver : ``"fddp"`` (Box-FDDP, torque bounds) or ``"csqp"`` (mim-solvers, torque,
        velocity and position limits as constraints).
    iters : solver iterations per solve [-]; every : control periods between solves [-].
    limits : the run's JointLimits (None: the arm's URDF limits).
    """

    name = "mpc"
    space = "task"  # built with a task space; ``space="joint"`` tracks q_d, v_d instead
    needs = ("q", "v")
    uses_limits = True
    avoids_collisions = True  # a run with collision checks gives it ``collision``
    # crocoddyl and mim-solvers are C++: an exception thrown where it cannot be caught ends
    # the process (docs/mpc.md), so a run of this law keeps its rows on disk as it goes
    may_abort = True
    diagnostics_name = "solver"

    def __init__(self, robot, task=None, *, space: str = "task", horizon=None, knot_dt=None,
                 solver: str = "fddp", iters: int = 1, every: int = 1,
                 limits: JointLimits | None = None, filter: str = "qp", collision=None):
        super().__init__(robot)
        from stack.model.optimal_control import require_crocoddyl

        require_crocoddyl()  # a crash in a child process, not here

        default_horizon, default_knot_dt = defaults_for(robot.name)
        self.horizon = default_horizon if horizon is None else horizon
        self.knot_dt = default_knot_dt if knot_dt is None else knot_dt
        self.solver_name, self.iters, self.every = solver, iters, every
        validate(self.horizon, self.knot_dt, solver, iters, every, filter=filter)
        self.tracks = space
        self.limits = limits if limits is not None else JointLimits.of(robot)
        self.task = task if space == "task" else None
        self.kept = self.limits.tightened(MARGIN) if solver == "csqp" else self.limits
        self.collision = collision
        self.constrained: list[int] | None = None  # the pairs the plan constrains (csqp)
        self._python_only = False  # every part in Python (make_controller's backend="python")
        self._preview = None
        self._make_problem(None)
        self.tau_max = np.asarray(self.limits.tau_max, dtype=float)
        self.filter_name = filter
        self.filter = (LimitFilter(robot, self.limits, collision=collision)
                       if filter == "qp" else None)
        if collision is not None and filter == "none" and solver != "csqp":
            warnings.warn(f"mpc with --mpc-solver {solver} and --mpc-filter none keeps no "
                          "collision pair apart (its plan has no state constraints): the run "
                          "only reports them; give --mpc-solver csqp or --mpc-filter qp",
                          stacklevel=2)
        self.record = SolverRecord(solver)
        self._reset_plan()

    def _make_problem(self, distance) -> None:
        from stack.controllers.mpc.problem import MPCProblem

        self.mpc = MPCProblem(self.robot, self.task, self.kept, self.horizon, self.knot_dt,
                              self.solver_name, distance)
        self.solver = self.mpc.solver
        if self.solver_name == "csqp":
            self.solver.termination_tolerance = CSQP_TOLERANCE
            self.solver.max_qp_iters = CSQP_QP_ITERS
        self.step_kernel = None  # the compiled solve (kernels/mpc.cpp), where one applies
        from stack.controllers import kernels

        if not self._python_only and kernels.mpc_step_unavailable() is None:
            track = ("state" if self.task is None else
                     "placement" if self.task.kind == "pose" else "translation")
            self.step_kernel = kernels.EXTENSION.MPCStep(self.solver, self.model, {
                "times": self.mpc.times, "tau_max": np.asarray(self.limits.tau_max, dtype=float),
                "track": track})
            self._preview_to_kernel()

    def _preview_to_kernel(self) -> None:
        """The sampled preview's rows to the compiled solve, which reads the knots' references
        from them (MPC._ahead's arithmetic)."""
        preview = self._preview
        if self.step_kernel is None or preview is None or callable(preview):
            return
        t0, dt, r = preview
        task = self.task
        S = task.S if task is not None and task.kind == "planar" else None
        self.step_kernel.set_preview(t0, dt, r.q, r.v, None if task is None else r.x, S)

    def run_parts_in_python(self) -> None:
        """Every part of the law on its Python body (``make_controller(...,
        backend="python")``): the solve and the limit filter."""
        self._python_only = True
        self.step_kernel = None
        if self.filter is not None:
            self.filter.kernel = None
            self.filter.run_parts_in_python()  # its collision rows

    def _constrain_pairs(self, q: np.ndarray) -> None:
        """With CSQP and collision pairs, the problem rebuilt with the distance constraints
        of the pairs the reference's path (or q) brings near (once a law's life)."""
        if self.constrained is not None or self.collision is None or self.solver_name != "csqp":
            return
        from stack.controllers.mpc.distance import constrained_pairs

        rows = q[None]
        if self._preview is not None and not callable(self._preview):
            reference = self._preview[2]
            rows = np.vstack([reference.q[:: max(1, len(reference.q) // 500)], q[None]])
        c = self.collision
        self.constrained = constrained_pairs(c, rows, c.margin)
        if self.constrained:
            self._make_problem((c.geom, [c.pairs[k] for k in self.constrained], c.margin))

    # ------------------------------------------------------------------ the reference ahead
    def set_preview(self, t: np.ndarray, reference) -> None:
        """The run's reference rows (:class:`~stack.reference.ReferenceArrays`) at the times
        ``t`` [s] (uniform): the samples each solve reads at t + i·knot_dt, interpolated
        linearly between rows and held at the last."""
        self._preview = (float(t[0]), float(t[1] - t[0]) if len(t) > 1 else 1.0, reference)
        self._preview_to_kernel()

    def follow(self, reference_at) -> None:
        """Read the reference ahead from ``reference_at(t) -> Reference`` at each solve (a
        live reference that can change during the run: ``--interactive``'s target), instead
        of the sampled rows of :meth:`set_preview`."""
        self._preview = reference_at

    def _ahead(self, t: float, ref: Reference):
        """(q_d, v_d, x_d) at the N+1 knots from t."""
        n = self.horizon + 1
        if callable(self._preview):
            rows = [self._preview(t + tau) for tau in self.mpc.times]
            q_d = np.array([r.q for r in rows], dtype=float)
            v_d = np.array([r.v for r in rows], dtype=float)
            x_d = None if rows[0].x is None else np.array([r.x for r in rows], dtype=float)
            return q_d, v_d, x_d
        if self._preview is None:
            rows = lambda value: None if value is None else np.repeat(  # noqa: E731
                np.asarray(value, dtype=float)[None], n, axis=0)
            return rows(ref.q), rows(ref.v), rows(ref.x)
        t0, dt, r = self._preview
        index = (t - t0 + self.mpc.times) / dt
        last = len(r.q) - 1
        index = np.clip(index, 0.0, last)
        lo = np.minimum(np.floor(index + 1e-9).astype(int), last)
        hi = np.minimum(lo + 1, last)
        w = np.clip(index - lo, 0.0, 1.0)[:, None]

        def at(values):
            if values is None:
                return None
            return values[lo] * (1.0 - w) + values[hi] * w

        q_d = at(r.q)
        if self.model.nq != self.model.nv:
            q_d = np.array([pin.normalize(self.model, q) for q in q_d])
        return q_d, at(r.v), at(r.x)

    # ------------------------------------------------------------------ a run
    def _reset_plan(self) -> None:
        # (t of the solve, xs (N+1, nx), us (N, nu), K (N, nu, ndx)); xs, us None where the
        # compiled solve keeps them (read by plan() when needed), K None until used
        self._plan = None
        self._guess = None  # the last solve's initial guess and iterations (the bench's floor)
        self._k = 0
        if self.step_kernel is not None:
            self.step_kernel.forget_plan()

    def plan(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        """The plan held: (t of its solve [s], xs (N+1, nx), us (N, nu)); None before the
        first solve."""
        if self._plan is None:
            return None
        t_plan, xs, us, K = self._plan
        if xs is None:
            xs, us = self.step_kernel.plan()
            self._plan = (t_plan, xs, us, K)
        return t_plan, xs, us

    def last_guess(self) -> tuple[list, list, int] | None:
        """The initial guess (xs, us lists) and iterations of the last solve: the problem it
        solved is the law's own, as that solve left it (the bench solves it again)."""
        if self._guess is None:
            return None
        if self._guess[0] is None:  # the compiled solve's, read when asked
            xs, us = self.step_kernel.guess()
            self._guess = (xs, us, self._guess[2])
        return self._guess

    def reset(self, dt: float) -> None:
        super().reset(dt)
        if self.filter is not None:
            self.filter.reset(dt)
        self._reset_plan()
        self.record = SolverRecord(self.solver_name)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        start = time.perf_counter()
        x = np.concatenate([q, v])
        solve = self._plan is None or self._k % self.every == 0
        self._k += 1
        if solve:
            u = self._solve(t, x, ref)
        else:
            u = self._feedback(t, x)
        u = np.clip(u, -self.tau_max, self.tau_max)
        if self.filter is not None:
            u = self.filter.filter(t, q, v, u)
        self.record.step_us(solve, (time.perf_counter() - start) * 1e6)
        return u

    def _warm_start(self, t: float, x: np.ndarray):
        if self._plan is None:
            return self.mpc.cold_start(x)
        t_plan, xs, us, _ = self._plan
        mpc, model = self.mpc, self.model
        nq, n = model.nq, self.horizon
        times = mpc.times
        s = t - t_plan + times  # the new knots' times on the old plan's clock [s]
        j = np.clip(np.searchsorted(times, s + 1e-12, side="right") - 1, 0, n - 1)
        f = np.clip((s - times[j]) / (times[j + 1] - times[j]), 0.0, 1.0)
        past = s >= times[-1]  # past the plan's end: its last knot, its last control
        j, f = np.where(past, n, j), np.where(past, 0.0, f)
        exact = (f <= 1e-9) | (j >= n)
        hi = np.minimum(j + 1, n)
        if nq == model.nv:  # a vector configuration space: q interpolates linearly
            w = np.where(exact, 0.0, f)[:, None]
            xs_new = xs[j] * (1.0 - w) + xs[hi] * w
        else:
            xs_new = np.array([xs[a] if e else np.concatenate([
                pin.interpolate(model, xs[a][:nq], xs[a + 1][:nq], g),
                xs[a][nq:] * (1 - g) + xs[a + 1][nq:] * g]) for a, g, e in zip(j, f, exact)])
        xs_new[0] = x
        # the controls interpolated too (piecewise constant, a fractional shift of a period
        # would hold u₀ for ever)
        k = np.minimum(j[:n], n - 1)
        w = np.where((f[:n] > 1e-9) & (k + 1 < n), f[:n], 0.0)[:, None]
        us_new = us[k] * (1.0 - w) + us[np.minimum(k + 1, n - 1)] * w
        return list(xs_new), list(us_new)

    def _solve(self, t: float, x: np.ndarray, ref: Reference) -> np.ndarray:
        self._constrain_pairs(x[: self.model.nq])
        mpc, solver = self.mpc, self.solver
        iters = self.iters if self._plan is not None else max(self.iters, FIRST_ITERS)
        if self.task is not None and self.task.kind == "planar":
            mpc.plane_offset = self._frame_position(x[: self.model.nq])
        if self.step_kernel is not None:
            return self._solve_compiled(t, x, ref, iters)
        q_d, v_d, x_d = self._ahead(t, ref)
        mpc.set_references(q_d, v_d, x_d)
        mpc.set_state(x)
        xs0, us0 = self._warm_start(t, x)
        self._guess = (xs0, us0, iters)
        start = time.perf_counter()
        solver.solve(xs0, us0, iters, False)
        solve_us = (time.perf_counter() - start) * 1e6
        xs, us = np.array(solver.xs), np.array(solver.us)
        finite = bool(np.all(np.isfinite(xs)) and np.all(np.isfinite(us)))
        self.record.solve(solve_us, solver, us, self.tau_max)
        self._check(t, finite, np.linalg.norm(xs[:, self.model.nq:], axis=1).max())
        self._plan = (t, xs, us, solver.K if self.every > 1 else None)  # K read when used
        return us[0].copy()

    def _solve_compiled(self, t: float, x: np.ndarray, ref: Reference, iters: int
                        ) -> np.ndarray:
        """:meth:`_solve` from the references on, as one call of the compiled solve: the
        knots' references read by the kernel from its copy of the sampled preview, or, for
        a live or held reference, from :meth:`_ahead`; recorded and checked as in Python."""
        mpc, kernel = self.mpc, self.step_kernel
        mpc.set_state(x)
        shift = 0.0 if self._plan is None else t - self._plan[0]
        if self._preview is not None and not callable(self._preview):
            offset = mpc.plane_offset if self.task is not None and self.task.kind == "planar" \
                else None
            result = kernel.solve_ahead(t, shift, x, iters, offset)
        else:
            q_d, v_d, x_d = self._ahead(t, ref)
            targets = None if self.task is None else mpc.frame_target_rows(x_d)
            result = kernel.solve(shift, x, np.concatenate([q_d, v_d], axis=1), targets, iters)
        u0, solve_us, iterations, cost, stop, excess, step_length, finite, speed = result
        self._guess = (None, None, iters)
        self.record.solved(solve_us, self.solver, iterations, cost, stop, excess, step_length)
        self._check(t, finite, speed)
        self._plan = (t, None, None, self.solver.K if self.every > 1 else None)
        return u0

    def _check(self, t: float, finite: bool, speed: float) -> None:
        """ControlFailed for a plan that is not finite, or whose joint speed [rad/s] passes
        STATE_BOUND."""
        if not finite:
            raise ControlFailed(t, f"the {self.solver_name} solve of mpc gave a plan that is "
                                   "not finite")
        if speed > STATE_BOUND:
            raise ControlFailed(t, f"the {self.solver_name} solve of mpc diverged: its plan's "
                                   f"joint speed reaches {speed:.3g} rad/s")

    def _feedback(self, t: float, x: np.ndarray) -> np.ndarray:
        t_plan, xs, us = self.plan()
        K = self._plan[3]
        if not isinstance(K, np.ndarray):  # the Riccati gains, converted at the first use
            K = np.array(K)
            self._plan = (t_plan, xs, us, K)
        tau = t - t_plan
        i, f = self.mpc.locate(tau)
        nq = self.model.nq
        a, b = xs[i], xs[i + 1]
        q_hat = pin.interpolate(self.model, a[:nq], b[:nq], f)
        v_hat = a[nq:] * (1 - f) + b[nq:] * f
        dx = np.concatenate([pin.difference(self.model, q_hat, x[:nq]), x[nq:] - v_hat])
        return us[i] - K[i] @ dx

    def _frame_position(self, q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.task.frame_id].translation.copy()

    # ------------------------------------------------------------------ the record
    def diagnostics(self) -> dict[str, np.ndarray]:
        arrays = self.record.arrays()
        if self.filter is not None:  # its QP's per-step record, as the QP laws log theirs
            arrays.update({f"mpc_filter_{k.removeprefix('qp_')}": v
                           for k, v in self.filter.diagnostics().items()})
        return arrays

    def diagnostics_summary(self) -> dict:
        block = self.record.summary(horizon=self.horizon, knot_dt=self.knot_dt,
                                    iters=self.iters, every=self.every, space=self.tracks)
        block["filter"] = ({**self.filter.diagnostics_summary(), "backend": self.filter.backend}
                           if self.filter is not None else "none")
        if self.collision is not None:
            names = self.collision.names
            block["collision"] = {
                "plan_constrains": [list(names[k]) for k in (self.constrained or [])],
                "filter_rows": self.filter is not None}
        return block

    @property
    def compiled_parts(self) -> tuple[str, ...]:
        """The parts of this law that run compiled: ``"solve"`` (kernels/mpc.cpp),
        ``"filter"`` (the limit filter's QP) and the filter's ``"collision rows"``, each where
        it applies; the rest of the step, and the law's ``backend``, is Python."""
        parts = ("solve",) if self.step_kernel is not None else ()
        if self.filter is not None:
            parts += ("filter",) if self.filter.kernel is not None else ()
            parts += self.filter.compiled_parts  # its collision rows
        return parts

    @property
    def gains(self) -> dict:
        return {}

    def __repr__(self) -> str:
        return (f"MPC({self.robot.name!r}, {self.tracks}, solver={self.solver_name}, "
                f"horizon={self.horizon}, knot_dt={self.knot_dt:g}, iters={self.iters}, "
                f"every={self.every}, filter={self.filter_name}"
                + (f"; compiled: {', '.join(self.compiled_parts)}" if self.compiled_parts
                   else "") + ")")


__all__ = ["MPC", "SOLVERS"]
