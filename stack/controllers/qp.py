"""Limits as constraints: quadratic programs solved with ProxQP (``proxsuite``) at every step.

With e = x_d − x (or q_d − q), ė its rate, the limits of :class:`~stack.model.limits.JointLimits`
and the acceleration bounds a_lo ≤ a ≤ a_hi that keep the position and velocity limits over
the next period (:func:`~stack.model.limits.acceleration_bounds`, after Del Prete, RA-L 2018):

- ``qp-inverse-dynamics`` (task space), decision variable a [rad/s²]:
      min ½‖J a − (ẍ_d + Kd ė + Kp e − J̇ v)‖² + ½ ε ‖a‖²
      s.t. τ_min ≤ M a + n ≤ τ_max,   a_lo ≤ a ≤ a_hi,         τ = M a + n
  with ε = max(1e-12 tr(JᵀJ), μ), μ the damping of a near-singular J (0 away from it). On a
  redundant arm the posture is a term of a much lower weight in the same QP, not a second one:
      min ½‖J a − (ẍ* − J̇ v)‖² + ½ ε ‖a − a_posture‖²,  ε = max(1e-6 tr(JᵀJ), μ),
  a_posture = Kp_n (q_home − q) − Kd_n v. As ε → 0 its solution tends to the strict two-level
  hierarchy's (the task first, then the posture among the task's best accelerations); at
  ε = 1e-6 tr(JᵀJ) the task acceleration is short of ẍ* by ε (J Jᵀ + ε I)⁻¹ (ẍ* − J̇ v −
  J a_posture), about 1e-6 of it (tested), and one QP a step is solved instead of two. (A
  strict hierarchy of two QPs gave the same presets' figures at twice the solver time; a
  weight of 1e-3 instead traded the posture away whenever a constraint bound, and the arm
  drifted: UR5 fast circle 27 mm RMS against 9.9 mm for the clipped law.)
- ``qp-computed-torque`` (joint space): the same with the cost ½‖a − (a_d + Kd ė + Kp e)‖².
- ``qp-resolved-rate`` (kinematic), decision variable q̇ [rad/s]:
      min ½‖J q̇ − (ẋ_d + Kp e)‖² + ½ λ ‖q̇‖²
      s.t. max(−v_max, (q_min − q)/dt) ≤ q̇ ≤ min(v_max, (q_max − q)/dt)

Where the minimiser of the cost alone meets every constraint it is the QP's solution (a convex
QP, all multipliers zero), so it is taken without calling the solver: then the torque laws give
the operational-space and computed-torque torques. Otherwise ProxQP solves the QP, warm-started
from its previous solution. When the torque bounds and the acceleration bounds cannot all hold
(a state the torque limits cannot keep viable), the acceleration bounds are relaxed by a slack
s ≥ 0 with an exact (linear) penalty, a_lo − s ≤ a ≤ a_hi + s, cost + w_slack·Σs: the torque
bounds never are, so the command never exceeds its limit.

With the torque box non-empty the relaxed QP always has a solution, so a failed solve is
ProxQP's failure, not the problem's: each solve that fails warm is retried cold on a new
ProxQP problem (:class:`DenseQP`), and where the relaxed QP fails even so the law falls back
to the torque rows alone (min cost s.t. τ_min ≤ M a + n ≤ τ_max, the acceleration bounds
dropped), and where that fails too to the cost's minimiser with its torque clipped to the box.
A run is never ended by the solver; only a problem that is not finite (no minimiser) is a
:class:`~stack.errors.ControlFailed` naming the time and ProxQP's status, never a NaN torque.
(``qp-resolved-rate``'s QP is a box alone: its fallback is the minimiser clipped to it.)

In a run with collision checks the pairs closer than an influence distance add inequality rows
(:mod:`stack.controllers.avoidance`): a velocity damper to ``qp-resolved-rate``, its
acceleration form with a braking term to the torque laws. The torque laws' kernels take the
rows too (``kernels/qp_laws.cpp``, the rows from ``kernels/collision.cpp``);
``qp-resolved-rate`` with rows runs in Python, its rows compiled where the kernels are built.

Each step's outcome is recorded (:meth:`QPLaw.diagnostics`): ``status`` (0 the cost's
minimiser was feasible, 1 solved by ProxQP, 2 solved with the acceleration bounds relaxed,
3 the fallback to the torque bounds alone, 4 the fallback to the clipped minimiser), ProxQP's
``iterations``, the number of ``active`` inequality constraints and the ``solve_us`` [µs] of
the solve; summary.json's ``solver.status_counts`` counts the steps of each.

The law is greedy: it keeps the bounds of the next period only. Where the torque available
cannot hold a velocity bound (the arm too fast for its torques to stop in one period), the
relaxed QP leaves it, by the least it can; a one-step law cannot see that coming. The run's
summary then says which joint went farthest beyond its limit, from when and by how much
(``metrics.limits``, :class:`~stack.model.limits.ExcessMeter`).
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from stack._checks import as_gain
from stack.controllers import dense_qp
from stack.controllers.active_set import solve_with_rows
from stack.controllers.avoidance import Avoidance, rate_with_rows, stack_rows
from stack.controllers.base import Controller
from stack.controllers.dense_qp import DenseQP
from stack.controllers.qp_problem import (
    ACTIVE_TOL,
    Problem,
    active_count,
    is_solved,
    polish_box,
    relaxed_problem,
    singular_damping,
)
from stack.errors import ControlFailed
from stack.model._pin import mass_matrix
from stack.model.limits import JointLimits, acceleration_bounds
from stack.model.robot import Robot
from stack.reference import Reference
from stack.task_space import TaskSpace

REGULARISATION = 1e-12  # ε, relative to the trace of JᵀJ [-]
POSTURE_WEIGHT = 1e-6  # a redundant arm's posture term ε ‖a − a_posture‖², ε relative to tr(JᵀJ)
W_SLACK = 1e3  # exact penalty on relaxed acceleration bounds (above their multipliers)
W_SLACK_QUADRATIC = 1e-3  # keeps the relaxed QP strictly convex
# a minimiser whose torque is over its bound by at most this share of max(1, τ_max) [-] counts
# as on it, and is clipped onto it: a command on a torque bound (Box-FDDP's, clamped, through
# the mpc law's limit filter) is over it or not by rounding in M a + n alone, which differs
# between the Python body and the kernel, and a QP solved on one side only left the two
# warm-started apart at the next step (3.6e-4 N·m on mpc-panda-circle, measured)
TORQUE_ROUNDING = 1e-12
# the share of each position range and velocity limit the QPs keep in reserve for the plant's
# integration error (the bounds are exact for an acceleration held over the period, the plant's
# acceleration varies within it)
MARGIN = 1e-3
DAMPING = 1e-6  # λ of qp-resolved-rate [-]
STATUS = {0: "unconstrained minimiser feasible", 1: "solved", 2: "solved, bounds relaxed",
          3: "fallback: torque bounds alone", 4: "fallback: minimiser clipped"}


class QPLaw(Controller):
    """What the QP laws share: the limits, the per-step record and the last problem solved
    (``last``, a :class:`Problem`; None after a relaxed solve or a clipped minimiser; after
    the fallback to the torque bounds, that problem). On the compiled backend
    (``qp-computed-torque``, ``qp-inverse-dynamics``: ``kernels/qp_laws.cpp``) the kernel keeps
    the record, read by :meth:`diagnostics`, but not the problems: ``last`` and ``solved``
    are the Python body's. Given ``collision`` (a run's pairs, its own copy), the law keeps
    them apart by the rows of :mod:`stack.controllers.avoidance` (``avoidance``; the torque
    laws' kernels compute them too; where the step runs in Python, the rows run compiled if
    the kernels have them: :attr:`compiled_parts`)."""

    uses_limits = True
    avoids_collisions = True  # a run with collision checks gives it ``collision``

    def __init__(self, robot: Robot, limits: JointLimits | None = None, collision=None):
        super().__init__(robot)
        self.limits = limits if limits is not None else JointLimits.of(robot)
        self.kept = self.limits.tightened(MARGIN)  # what the constraints keep
        self.avoidance = None if collision is None else Avoidance(collision)
        self._record: list[tuple[int, int, int, float]] = []
        self.last: Problem | None = None
        self.solved: list[Problem] = []  # the QPs ProxQP solved at the last step (bench)
        self._sized: dict[tuple, DenseQP] = {}  # ProxQP problems with collision rows, by size
        self._new_solvers()

    def reset(self, dt: float) -> None:
        """Start a run: the record cleared and ProxQP's solvers new (a warm start, a
        preconditioner and step sizes from an earlier run would make two runs of the same
        setup differ)."""
        super().reset(dt)
        self._record = []
        self.last, self.solved, self._sized = None, [], {}
        self._new_solvers()
        if self.avoidance is not None:
            self.avoidance.reset()
        if self.kernel is not None:
            self.kernel.reset_qp()

    def run_parts_in_python(self) -> None:
        """Every part of the law on its Python body (``make_controller(...,
        backend="python")``): the collision rows too (else compiled where the kernels have
        them, :meth:`~stack.collision.distance.Collision.rows`)."""
        if self.avoidance is not None:
            self.avoidance.collision.kernel = None

    @property
    def compiled_parts(self) -> tuple[str, ...]:
        """The parts of this law that run compiled though its step runs in Python:
        ``"collision rows"`` (kernels/collision.cpp) where it has them and the kernels do
        (none when the law's kernel runs the whole step, rows included)."""
        a = self.avoidance
        if self.kernel is not None or a is None or a.collision.kernel is None:
            return ()
        return ("collision rows",)

    def row_counts(self) -> np.ndarray:
        """The collision rows of each step so far (the kernel's record where it runs the
        law); empty without collision checks."""
        if self.avoidance is None:
            return np.zeros(0, dtype=int)
        if self.kernel is not None:
            return self.kernel.row_counts().astype(int)
        return np.asarray(self.avoidance.counts, dtype=int)

    def _new_solvers(self) -> None:
        """Fresh ProxQP problems for the next run (built here, at construction and at
        every reset; a subclass that solves QPs of its own overrides it)."""

    def _sized_qp(self, *shape: int) -> DenseQP:
        """The ProxQP problem of this shape (collision rows vary in number), made once a run."""
        qp = self._sized.get(shape)
        if qp is None:
            qp = self._sized[shape] = DenseQP(*shape)
        return qp

    def kernel_params(self) -> dict:
        """What the compiled kernel copies besides gains and task: the limits kept and the
        solver's settings (``stack.controllers.kernels.params``)."""
        kept = self.kept
        return {
            "limits": {"q_min": kept.q_min, "q_max": kept.q_max, "v_max": kept.v_max,
                       "a_max": kept.a_max, "tau_max": self.limits.tau_max},
            # ProxQP's settings read from dense_qp at each build, as DenseQP reads them
            "qp": {"eps_abs": dense_qp.EPS_ABS, "eps_primal_inf": dense_qp.EPS_PRIMAL_INF,
                   "rho": dense_qp.RHO, "max_iter": dense_qp.MAX_ITER,
                   "max_iter_in": dense_qp.MAX_ITER_IN, "w_slack": W_SLACK,
                   "w_slack_quadratic": W_SLACK_QUADRATIC, "regularisation": REGULARISATION,
                   "posture_weight": POSTURE_WEIGHT, "active_tol": ACTIVE_TOL,
                   "torque_rounding": TORQUE_ROUNDING},
            **({} if self.avoidance is None else self.avoidance.kernel_params()),
        }

    def diagnostics(self) -> dict[str, np.ndarray]:
        """One entry per control step: status, iterations, active constraints, solve_us."""
        record = (self.kernel.record() if self.kernel is not None
                  else np.array(self._record, dtype=float).reshape(-1, 4))
        return {"qp_status": record[:, 0].astype(np.int8),
                "qp_iterations": record[:, 1].astype(np.int32),
                "qp_active": record[:, 2].astype(np.int32), "qp_solve_us": record[:, 3]}

    def diagnostics_summary(self) -> dict:
        d = self.diagnostics()
        n = len(d["qp_status"])
        if not n:
            return {"steps": 0}
        solved = d["qp_status"] > 0
        return {
            "steps": n,
            **({} if self.avoidance is None
               else {"collision_rows": self.avoidance.summary(self.row_counts())}),
            "status_counts": {STATUS[k]: int(np.count_nonzero(d["qp_status"] == k))
                              for k in STATUS},
            "iterations": {"mean": float(d["qp_iterations"].mean()),
                           "max": int(d["qp_iterations"].max())},
            "active": {"steps": int(np.count_nonzero(d["qp_active"])),
                       "max": int(d["qp_active"].max())},
            "solve_us": {"mean_of_solves": float(d["qp_solve_us"][solved].mean())
                         if solved.any() else 0.0,
                         "max": float(d["qp_solve_us"].max())},
        }

    def _fail(self, t: float, status: str, iterations: int) -> ControlFailed:
        return ControlFailed(
            t, f"the QP of {self.name} has no solution (ProxQP: {status} after {iterations} "
            "iterations)")


class _AccelerationQP(QPLaw):
    """The torque QP in a: cost ½ aᵀ H a + gᵀ a, torque rows M a + n, acceleration box."""

    def _new_solvers(self) -> None:
        nv = self.robot.nv
        self._qp = DenseQP(nv, 0, nv)
        self._relaxed = DenseQP(2 * nv, 0, 3 * nv)
        self._box = DenseQP(nv, 0, nv)  # the fallback: the torque rows alone

    def _torque(self, t, q, v, H, g, M, n, a) -> np.ndarray:
        """τ = M a + n for the QP's solution a; ``a`` is the cost's minimiser (−H⁻¹g). With
        collision rows (C a ≥ c_lo, :mod:`stack.controllers.avoidance`) they join the torque
        rows, and the relaxed QP's slack covers them; the last two fallbacks drop them."""
        tau_max = self.limits.tau_max
        a_lo, a_hi = acceleration_bounds(q, v, self.dt, self.kept)
        rows = (None if self.avoidance is None
                else self.avoidance.acceleration_rows(q, v, self.dt))
        start = time.perf_counter()
        tau = M @ a + n
        l, u = -tau_max - n, tau_max - n
        C, cl, cu = (M, l, u) if rows is None else stack_rows(M, l, u, *rows)
        over = abs(tau) - tau_max - TORQUE_ROUNDING * np.maximum(1.0, tau_max)
        if (a_lo - a).max() <= 0 and (a - a_hi).max() <= 0 and over.max() <= 0 \
                and (rows is None or (rows[0] @ a - rows[1]).min() >= 0):
            self._record.append((0, 0, 0, (time.perf_counter() - start) * 1e6))
            self.last = Problem(H, g, None, None, C, cl, cu, a_lo, a_hi, a, None, None)
            self.solved = []
            return np.clip(tau, -tau_max, tau_max)  # (on its bound to rounding: onto it)
        if rows is None:
            problem, status, iterations = self._qp.solve(H, g, None, None, C, cl, cu, a_lo, a_hi)
        else:  # exactly, by the active-set method (stack.controllers.active_set says why)
            problem, status, iterations = solve_with_rows(H, g, C, cl, cu, a_lo, a_hi)
        code = 1
        if not is_solved(status):  # torque, acceleration (and collision) bounds in conflict
            problem, status, iterations = self._solve_relaxed(H, g, M, l, u, a_lo, a_hi, rows)
            code = 2
        if not is_solved(status):  # ProxQP failed on a QP that has a solution: the torque box
            inf = np.full(len(g), np.inf)
            problem, status, iterations = self._box.solve(H, g, None, None, M, l, u, -inf, inf)
            code = 3
        self.solved = [problem]
        if not is_solved(status):  # and where even that fails, the minimiser's torque clipped
            if not np.all(np.isfinite(tau)):
                raise self._fail(t, status, iterations)
            self._record.append((4, iterations, 0, (time.perf_counter() - start) * 1e6))
            self.last = None
            return np.clip(tau, -tau_max, tau_max)
        self._record.append((code, iterations, active_count(problem),
                             (time.perf_counter() - start) * 1e6))
        a = problem.x[: self.robot.nv]
        self.last = problem if code != 2 else None
        # feasible to ProxQP's tolerance: the torque within it of its bound, then clipped
        return np.clip(M @ a + n, -tau_max, tau_max)

    def _solve_relaxed(self, H, g, M, l, u, lb, ub, rows=None):
        """[a, s]: a_lo − s ≤ a ≤ a_hi + s, s ≥ 0, cost + W_SLACK Σ s; torque rows hard; and
        with collision rows a slack on them too (:func:`~.qp_problem.relaxed_problem`)."""
        C, lower = (np.zeros((0, len(g))), np.zeros(0)) if rows is None else rows
        problem = relaxed_problem(H, g, M, l, u, lb, ub, C, lower, W_SLACK, W_SLACK_QUADRATIC)
        qp = self._relaxed if rows is None else self._sized_qp(len(problem[1]), 0,
                                                                len(problem[5]))
        return qp.solve(*problem)


class QPComputedTorque(_AccelerationQP):
    """Joint-space computed torque as a QP under torque, position and velocity limits."""

    name = "qp-computed-torque"
    gain_names = ("kp", "kd")
    gain_units = {"kp": "1/s²", "kd": "1/s"}

    def __init__(self, robot: Robot, kp=4.0, kd=4.0, limits: JointLimits | None = None,
                 collision=None):
        super().__init__(robot, limits, collision)
        self.set_gains(kp=kp, kd=kd)
        self._H = np.eye(robot.nv)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        model, data = self.model, self.data
        a_star = ref.a + self._kd(ref.v - v) + self._kp(pin.difference(model, q, ref.q))
        M = mass_matrix(model, data, q)
        n = pin.nonLinearEffects(model, data, q, v)
        return self._torque(t, q, v, self._H, -a_star, M, n, a_star)


class QPInverseDynamics(_AccelerationQP):
    """Task-space inverse dynamics (operational-space control) as a QP under the limits."""

    name = "qp-inverse-dynamics"
    space = "task"
    needs = ("x", "dx", "ddx")
    takes_posture = True
    gain_names = ("kp", "kd")
    gain_units = {"kp": "1/s²", "kd": "1/s"}

    def __init__(self, robot: Robot, task: TaskSpace, kp=4.0, kd=4.0, kp_posture=10.0,
                 kd_posture=None, limits: JointLimits | None = None, collision=None):
        super().__init__(robot, limits, collision)
        self.redundant = task.m < robot.nv
        self.task = task
        self.set_gains(kp=kp, kd=kd)
        kp_n = as_gain("kp_posture", kp_posture, robot.nv)
        kd_n = as_gain("kd_posture", 2 * np.sqrt(np.diag(kp_n)) if kd_posture is None
                       else kd_posture, robot.nv)
        self._kp_n, self._kd_n = np.diag(kp_n).copy(), np.diag(kd_n).copy()
        self.q_home = robot.home.copy()

    def kernel_params(self) -> dict:
        return {**super().kernel_params(), "posture": {
            "q_home": self.q_home, "kp": np.diag(self._kp_n), "kd": np.diag(self._kd_n)}}

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        model, data = self.model, self.data
        st = self.task.evaluate(model, data, q, v)
        J = st.J
        a_x = ref.ddx + self._kd(ref.dx - st.dx) + self._kp(self.task.error(ref.x, st.x)) - st.dJ_v
        H = J.T @ J
        JJt = J @ J.T
        mu = singular_damping(JJt)
        M = mass_matrix(model, data, q)
        n = pin.nonLinearEffects(model, data, q, v)
        if not self.redundant:
            H.flat[:: self.robot.nv + 1] += max(REGULARISATION * H.trace(), mu)
            g = -(J.T @ a_x)
            return self._torque(t, q, v, H, g, M, n, np.linalg.solve(H, -g))
        a_posture = self._kp_n * pin.difference(model, q, self.q_home) - self._kd_n * v
        eps = max(POSTURE_WEIGHT * H.trace(), mu)
        H.flat[:: self.robot.nv + 1] += eps
        g = -(J.T @ a_x) - eps * a_posture
        # the minimiser, −H⁻¹g = a_posture + Jᵀ(J Jᵀ + ε I)⁻¹(ẍ* − J̇v − J a_posture)
        JJt.flat[:: len(JJt) + 1] += eps
        a = a_posture + J.T @ np.linalg.solve(JJt, a_x - J @ a_posture)
        return self._torque(t, q, v, H, g, M, n, a)


class QPResolvedRate(QPLaw):
    """Resolved-rate (differential IK) as a QP under joint velocity and position limits."""

    name = "qp-resolved-rate"
    command = "velocity"
    space = "task"
    needs = ("x", "dx")
    gain_names = ("kp",)
    gain_units = {"kp": "1/s"}

    def __init__(self, robot: Robot, task: TaskSpace, kp=4.0, damping=DAMPING,
                 limits: JointLimits | None = None, collision=None):
        super().__init__(robot, limits, collision)
        self.task = task
        self.set_gains(kp=kp)
        self.damping = float(damping)
        self._zero = np.zeros(robot.nv)

    def _new_solvers(self) -> None:
        self._qp = DenseQP(self.robot.nv, 0, 0)

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint velocities [rad/s] that keep |q̇| ≤ v_max and q + q̇ dt inside the limits
        (a start outside a limit: back towards it, beyond v_max if need be). A model with
        nq ≠ nv (continuous joints) has no position limits: |q̇| ≤ v_max alone."""
        lim, dt = self.kept, self.dt
        if len(q) != len(lim.v_max):
            return -lim.v_max, lim.v_max.copy()
        lo = np.maximum(-lim.v_max, (lim.q_min - q) / dt)
        hi = np.minimum(lim.v_max, (lim.q_max - q) / dt)
        return np.minimum(lo, hi), np.maximum(hi, lo)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        st = self.task.evaluate(self.model, self.data, q, self._zero)
        J = st.J
        target = ref.dx + self._kp(self.task.error(ref.x, st.x))
        H = J.T @ J
        H.flat[:: self.robot.nv + 1] += self.damping
        g = -(J.T @ target)
        lo, hi = self.bounds(q)
        rows = None if self.avoidance is None else self.avoidance.velocity_rows(q)
        start = time.perf_counter()
        qdot = np.linalg.solve(H, -g)
        if rows is not None:
            return rate_with_rows(self, t, H, g, lo, hi, qdot, *rows, start)
        if (lo - qdot).max() <= 0 and (qdot - hi).max() <= 0:
            self._record.append((0, 0, 0, (time.perf_counter() - start) * 1e6))
            self.last = Problem(H, g, None, None, None, None, None, lo, hi, qdot, None, None)
            self.solved = []
            return qdot
        problem, status, iterations = self._qp.solve(H, g, None, None, None, None, None, lo, hi)
        self.solved = [problem]
        if not is_solved(status):  # ProxQP failed on a box (never empty): the minimiser clipped
            if not np.all(np.isfinite(qdot)):
                raise self._fail(t, status, iterations)
            self._record.append((4, iterations, 0, (time.perf_counter() - start) * 1e6))
            self.last = None
            return np.clip(qdot, lo, hi)
        polished = polish_box(H, g, lo, hi, problem.x, problem.z)
        if polished is not None:
            problem = problem._replace(x=polished[0], z=polished[1])
        self._record.append((1, iterations, active_count(problem),
                             (time.perf_counter() - start) * 1e6))
        self.last = problem
        return np.clip(problem.x, lo, hi)  # feasible to ProxQP's tolerance: exactly inside

