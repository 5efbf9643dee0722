"""Joint-space paths through waypoints, timed in fixed time or time-optimally under limits.

The path is a C² cubic spline through the waypoints, parametrised by its normalised chord
length s ∈ [0, 1], with zero slope at both ends (rest to rest). Two timings:

- :class:`FixedTimeSpline`: the waypoints at times proportional to their chord length over a
  given duration T (a C² spline in time, clamped: zero velocity at both ends);
- :class:`ToppraTrajectory`: the path parametrised time-optimally by toppra (TOPP-RA) under
  the joint velocity limits, optional acceleration limits and the torque limits held back by a
  margin (the torque constraint evaluated by Pinocchio's inverse dynamics, ``pin.rnea``).
  toppra meets its constraints at its grid points; the trajectory is then sampled densely
  (:data:`CHECK_SAMPLES` instants) and, where a limit is exceeded between grid points, slowed
  uniformly in time until none is (t ↦ t/k: velocities scale by 1/k, accelerations by 1/k²),
  so that the result keeps every limit on the dense check, a few per cent from optimal. The
  torque margin is met at toppra's grid points (between them, to about 1e-3 of it); the
  dense check holds the torques to the limits themselves.

Both give exact derivatives (spline derivatives, times the time scaling).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.errors import InvalidArgument
from stack.trajectories.base import Sample, Trajectory

CHECK_SAMPLES = 4000  # instants of the dense limit check of a toppra trajectory
GRID_POINTS = 400  # toppra's grid along the path
MAX_STRETCHES = 20


def chord_parameters(waypoints: np.ndarray) -> np.ndarray:
    """s_i ∈ [0, 1] of each waypoint, proportional to the cumulative chord length."""
    steps = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0])
        raise InvalidArgument(f"waypoints {i + 1} and {i + 2} are the same point: drop one")
    s = np.concatenate([[0.0], np.cumsum(steps)])
    return s / s[-1]


def peak_ratios(model: pin.Model, q, v, a, v_max, tau_max, a_max=None) -> dict:
    """The largest |v|/v_max, |τ|/τ_max (τ = rnea(q, v, a)) and, where ``a_max`` is given,
    |a|/a_max over the rows of q, v, a (a limit of inf: ratio 0)."""
    data = model.createData()
    tau = np.array([pin.rnea(model, data, q[i], v[i], a[i]) for i in range(len(q))])
    with np.errstate(divide="ignore", invalid="ignore"):
        out = {"velocity": float(np.nanmax(np.abs(v) / v_max)),
               "torque": float(np.nanmax(np.abs(tau) / tau_max))}
        if a_max is not None:
            out["acceleration"] = float(np.nanmax(np.abs(a) / a_max))
    return out


def _rows(points, width: int, what: str) -> np.ndarray:
    """``points`` as an (n ≥ 2, width) float array, or InvalidArgument saying what to give."""
    try:
        rows = np.asarray(points, dtype=float)
    except (TypeError, ValueError):  # rows of different lengths
        lengths = [len(np.atleast_1d(row)) for row in points]
        raise InvalidArgument(f"waypoints have rows of {lengths} values: give at least 2 "
                              f"waypoints of {width} {what} each") from None
    if rows.ndim != 2 or rows.shape[1] != width or len(rows) < 2:
        raise InvalidArgument(f"waypoints have shape {rows.shape}: give at least 2 waypoints "
                              f"of {width} {what} each")
    return rows


def check_waypoints(waypoints, nv: int, q_min=None, q_max=None) -> np.ndarray:
    """Waypoints as an (n, nv) array, at least two, finite, inside the position limits."""
    w = _rows(waypoints, nv, "joint values [rad]")
    if not np.all(np.isfinite(w)):
        raise InvalidArgument("waypoints must be finite numbers [rad]")
    if q_min is not None:
        outside = np.argwhere((w < q_min) | (w > q_max))
        if len(outside):
            i, j = outside[0]
            raise InvalidArgument(
                f"waypoint {i + 1} puts joint {j + 1} at {w[i, j]:.6g}, outside its limits "
                f"[{q_min[j]:.6g}, {q_max[j]:.6g}]"
            )
    return w


SINGULAR = 1e-3  # σ_min/σ_max of J below this: the path crosses a singularity [-]
CROSSING_CHECKS = 20  # configurations checked between two waypoints for a singularity


def _conditioning(task, data, q) -> float:
    J = task.evaluate(task.robot.model, data, q, np.zeros(task.robot.nv)).J
    sv = np.linalg.svd(J, compute_uv=False)
    return float(sv[-1] / max(sv[0], np.finfo(float).tiny))


def joint_waypoints(task, points) -> np.ndarray:
    """Task-space waypoints [m] (the task's coordinates, one waypoint a row) as joint ones:
    IK of each seeded with the previous one's solution (the first with home) and no random
    restart, so that the joint path follows one branch, each inside the joint limits
    (:func:`stack.kinematics.into_limits`). Refuses, naming the waypoint, one IK cannot reach
    from there (or only outside the limits), or where the path (each waypoint and
    CROSSING_CHECKS joint configurations between two) comes within SINGULAR of a
    singularity."""
    from stack.errors import NotConverged, Unreachable
    from stack.kinematics import ik_dls

    robot = task.robot
    x = _rows(points, task.m, "task coordinates [m]")
    data = robot.model.createData()
    q, out = robot.home.copy(), []
    for i, target in enumerate(x):
        try:
            q = ik_dls(task, target, q, restarts=0)
        except (NotConverged, Unreachable) as exc:
            raise InvalidArgument(
                f"task waypoint {i + 1} {np.round(target, 6).tolist()} m: IK from "
                f"{'home' if i == 0 else f'waypoint {i}'} does not reach it: {exc}"
            ) from None
        out.append(q.copy())
    for i in range(len(out)):
        span = [out[i]] if i == 0 else [out[i - 1] + s * (out[i] - out[i - 1])
                                        for s in np.linspace(0, 1, CROSSING_CHECKS + 1)[1:]]
        for qq in span:
            if _conditioning(task, data, qq) < SINGULAR:
                where = f"waypoint {i + 1}" if i == 0 else f"between waypoints {i} and {i + 1}"
                raise InvalidArgument(
                    f"the task path comes within {SINGULAR:g} of a singularity {where} "
                    "(σ_min/σ_max of J): move the waypoints away from it"
                )
    return np.array(out)


class FixedTimeSpline(Trajectory):
    """The waypoints in ``duration`` [s], at times proportional to their chord length, joined
    by a C² cubic spline with zero velocity at both ends."""

    def __init__(self, waypoints, duration: float):
        from scipy.interpolate import CubicSpline

        w = np.asarray(waypoints, dtype=float)
        self.dim, self.duration = w.shape[1], float(duration)
        if not (self.duration > 0 and np.isfinite(self.duration)):
            raise InvalidArgument(f"the duration must be positive [s], got {duration}")
        self.waypoints = w
        self._spline = CubicSpline(chord_parameters(w) * self.duration, w, bc_type="clamped")
        self.info = {"timing": "fixed", "duration": self.duration}

    def sample_many(self, t) -> Sample:
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        q, v, a = (self._spline(t, k) for k in range(3))
        held = (np.asarray(t) <= 0.0) | (np.asarray(t) >= self.duration)
        v[held], a[held] = 0.0, 0.0  # at rest before and after
        return Sample(q, v, a)

    def _describe(self) -> str:
        return f"{len(self.waypoints)} waypoints, tf={self.duration:g} s"


class ToppraTrajectory(Trajectory):
    """The spline path through ``waypoints`` parametrised time-optimally by toppra under the
    limits (module docstring). ``v_max``, ``tau_max`` [rad/s, N·m] per joint (inf: none),
    ``a_max`` [rad/s²] or None, ``torque_margin`` the fraction of each torque limit held back
    for feedback. ``info`` records what was asked and found."""

    def __init__(self, model: pin.Model, waypoints, v_max, tau_max, a_max=None,
                 torque_margin: float = 0.1):
        import toppra
        import toppra.algorithm as algorithm
        import toppra.constraint as constraint

        toppra.setup_logging("CRITICAL")  # its own warnings go to the log we do not show
        w = np.asarray(waypoints, dtype=float)
        self.dim = w.shape[1]
        self.waypoints = w
        if not 0.0 <= torque_margin < 1.0:
            raise InvalidArgument(f"--torque-margin must be in [0, 1), got {torque_margin}")
        self.model = model
        self.v_max, self.tau_max = np.asarray(v_max, float), np.asarray(tau_max, float)
        self.a_max = None if a_max is None else np.broadcast_to(np.asarray(a_max, float),
                                                                (self.dim,)).copy()
        path = toppra.SplineInterpolator(chord_parameters(w), w, bc_type="clamped")
        constraints = []
        if np.any(np.isfinite(self.v_max)):
            constraints.append(constraint.JointVelocityConstraint(
                np.c_[-self.v_max, self.v_max]))
        if self.a_max is not None:
            constraints.append(constraint.JointAccelerationConstraint(
                np.c_[-self.a_max, self.a_max]))
        held = self.tau_max * (1.0 - torque_margin)
        data = model.createData()
        if np.any(np.isfinite(held)):
            constraints.append(constraint.JointTorqueConstraint(
                lambda q, v, a: pin.rnea(model, data, q, v, a), np.c_[-held, held],
                np.zeros(self.dim),
                discretization_scheme=constraint.DiscretizationType.Interpolation))
        if not constraints:
            raise InvalidArgument("toppra timing needs a velocity, acceleration or torque limit")
        problem = algorithm.TOPPRA(constraints, path, parametrizer="ParametrizeConstAccel",
                                   gridpoints=np.linspace(0.0, 1.0, GRID_POINTS + 1))
        self._path = problem.compute_trajectory()
        status = problem.problem_data.return_code
        if self._path is None:
            raise InvalidArgument(
                f"toppra found no feasible timing of the path ({status.value}): a waypoint "
                "may ask for more torque than the limits give even at rest (gravity); raise "
                "--limit-scale or lower --torque-margin"
            )
        self.scale = 1.0  # t ↦ t / scale: the stretch of the dense check
        self.toppra_duration = float(self._path.duration)
        ratios = self._stretch_until_within(torque_margin)
        self.duration = self.toppra_duration * self.scale
        self.info = {"timing": "toppra", "status": status.value,
                     "toppra_duration": self.toppra_duration, "duration": self.duration,
                     "stretch": self.scale, "torque_margin": torque_margin,
                     "peak_ratios": ratios}

    def waypoint_times(self) -> np.ndarray:
        """The times [s] at which the trajectory passes its waypoints (toppra's time at each
        waypoint's path parameter, linear between its grid points, times the stretch)."""
        path = self._path  # (toppra's ParametrizeConstAccel: its grid _ss, its times _ts)
        return np.interp(chord_parameters(self.waypoints), path._ss, path._ts) * self.scale

    def _raw(self, t):
        """Samples of the stretched trajectory at times ``t`` inside [0, duration]."""
        u = t / self.scale
        k = self.scale
        return self._path(u), self._path(u, 1) / k, self._path(u, 2) / (k * k)

    def peak_ratios(self, samples: int = CHECK_SAMPLES) -> dict:
        """The largest |v|/v_max, |a|/a_max and |τ|/τ_max over dense samples (τ = rnea)."""
        t = np.linspace(0.0, self.toppra_duration * self.scale, samples)
        return peak_ratios(self.model, *self._raw(t), self.v_max, self.tau_max, self.a_max)

    def _stretch_until_within(self, margin: float) -> dict:
        for _ in range(MAX_STRETCHES):
            ratios = self.peak_ratios()
            over = max(ratios.values())
            if over <= 1.0:
                return ratios
            # velocities scale by 1/k, accelerations by 1/k², torques at most as 1/k (their
            # gravity part does not scale): stretch by the velocity ratio or the square root
            self.scale *= max(ratios["velocity"], ratios.get("acceleration", 0.0) ** 0.5,
                              min(ratios["torque"], 1.05), 1.0 + 1e-6)
        raise InvalidArgument(
            "the toppra trajectory still exceeds a limit after slowing it "
            f"{self.scale:.3g}×: the path asks for more than the limits give (gravity)"
        )

    def sample_many(self, t) -> Sample:
        t = np.asarray(t, dtype=float)
        inside = np.clip(t, 0.0, self.duration)
        q, v, a = self._raw(inside)
        held = (t <= 0.0) | (t >= self.duration)
        v[held], a[held] = 0.0, 0.0
        return Sample(q, v, a)

    def _describe(self) -> str:
        return f"{len(self.waypoints)} waypoints, toppra, tf={self.duration:.4g} s"
