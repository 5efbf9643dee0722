"""An energy-optimal joint trajectory through waypoints under the limits (``--trajectory
optimal``): one optimal-control problem over the whole motion, weighed against its duration.

For a duration T [s] the motion is the solution of the shooting problem of
:mod:`stack.trajectories.optimal_problem`: start and end at rest on the first and last
waypoint, each intermediate waypoint reached at its knot, the torques within
(1 − margin) τ_max, the velocities and positions within their limits, minimising the energy
∫ τᵀτ dt [N²·m²·s] (with a small velocity regularisation). The waypoints' knots are placed
at toppra's times through them (:class:`~stack.trajectories.waypoints.ToppraTrajectory`
under the same limits), as fractions of its duration T_min.

The duration minimises J(T) = ∫ τᵀτ dt + λ T (λ = ``time_weight`` [N²·m²]) by a golden-section
search over [T_min, T_MAX·T_min], each J from stage 1's solve (Box-FDDP) warm-started from
the nearest duration tried; ``tf`` fixes T instead (refused below T_min, toppra's
time-optimal duration along the spline path). Even at λ = 0 the search has an optimum where
gravity acts: holding the arm up costs ∫ g(q)ᵀ g(q) dt, which grows with T. Then stage 2
(CSQP) makes the limits and waypoints hard constraints at that T.

The reference is the knots' controls held over each interval and the dynamics integrated
from each knot state by RK4 in steps of at most H_FINE [s] (pin.aba): q and v are continuous
(C¹, to ``knot_gap``: where an interval's replay meets the next knot state, about 2e-4 rad/s
at 50 knots; the accelerations jump at the knots, as the held controls do), the inverse dynamics
of its samples give back the held controls, so the torque limits hold between the knots
too. Between the table's points, a quintic Hermite interpolant in (q, v, a) gives exact
derivatives. The samples are checked densely (CHECK_SAMPLES instants) against the limits.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from stack.errors import InvalidArgument
from stack.trajectories.base import Sample, Trajectory
from stack.trajectories.optimal_problem import OptimalProblem, time_scaled
from stack.trajectories.waypoints import ToppraTrajectory

KNOTS = 50  # intervals of the shooting problem [-]
T_MAX = 3.0  # the search's upper end, × T_min [-]
SEARCH_STEPS = 8  # golden-section evaluations after the first two
SEARCH_WAYPOINT_TOL = 1e-3  # a stage-1 solve further from a waypoint counts infeasible [rad]
WAYPOINT_TOL = 1e-4  # the reference's distance to each waypoint, at its knot [rad]
H_FINE = 1e-3  # the resampling's RK4 step at most [s]
CHECK_SAMPLES = 4000
GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def energy(model: pin.Model, trajectory: Trajectory, samples: int = CHECK_SAMPLES) -> float:
    """∫ τᵀτ dt [N²·m²·s] over [0, duration], τ = rnea(q, v, a) of ``samples`` instants
    (trapezoid)."""
    t = np.linspace(0.0, trajectory.duration, samples)
    s = trajectory.sample_many(t)
    data = model.createData()
    tau = np.array([pin.rnea(model, data, s.value[i], s.derivative[i], s.second_derivative[i])
                    for i in range(samples)])
    squared = np.sum(tau ** 2, axis=1)
    return float(np.sum((squared[1:] + squared[:-1]) * np.diff(t)) / 2.0)


class Stretched(Trajectory):
    """A finite trajectory run in ``duration`` [s] instead: t ↦ t·T₀/T (velocities × T₀/T,
    accelerations × (T₀/T)²)."""

    def __init__(self, trajectory: Trajectory, duration: float):
        self.inner, self.dim, self.duration = trajectory, trajectory.dim, float(duration)
        self.k = trajectory.duration / self.duration

    def sample_many(self, t) -> Sample:
        s = self.inner.sample_many(np.asarray(t, dtype=float) * self.k)
        return Sample(s.value, s.derivative * self.k, s.second_derivative * self.k ** 2)


def _hermite(tau: np.ndarray) -> np.ndarray:
    """The quintic Hermite basis (p0, p0', p0'', p1, p1', p1'') and its first two derivatives
    at τ ∈ [0, 1]: shape (3, len(τ), 6)."""
    c = np.array([  # rows: basis functions; columns: τ^0 … τ^5
        [1, 0, 0, -10, 15, -6], [0, 1, 0, -6, 8, -3], [0, 0, 0.5, -1.5, 1.5, -0.5],
        [0, 0, 0, 10, -15, 6], [0, 0, 0, -4, 7, -3], [0, 0, 0, 0.5, -1, 0.5]])
    powers = np.arange(6)
    out = np.zeros((3, len(tau), 6))
    for order in range(3):
        factor = np.ones(6)
        for d in range(order):
            factor *= np.maximum(powers - d, 0)
        exponent = np.maximum(powers - order, 0)
        out[order] = (tau[:, None] ** exponent * factor) @ c.T
    return out


class OptimalTrajectory(Trajectory):
    """The energy-optimal trajectory through ``waypoints`` (n ≥ 2, nv) [rad, inside the
    limits, checked by the caller] for ``model`` (nq = nv) under ``limits`` (JointLimits),
    torques held back by ``margin`` (module docstring). ``time_weight`` λ [N²·m²], or ``tf``
    [s] to fix the duration; ``knots`` intervals. ``info`` records the search, both solves and
    the comparison with toppra; ``toppra`` is the time-optimal trajectory it started from."""

    def __init__(self, model: pin.Model, waypoints, limits, margin: float = 0.1,
                 time_weight: float = 0.0, tf: float | None = None, knots: int = KNOTS):
        w = np.asarray(waypoints, dtype=float)
        self.model, self.waypoints, self.dim, self.limits = model, w, w.shape[1], limits
        if model.nq != model.nv:
            raise InvalidArgument("--trajectory optimal needs an arm whose configuration is "
                                  "its joint angles (nq = nv): no continuous joints")
        if not (time_weight >= 0 and np.isfinite(time_weight)):
            raise InvalidArgument(f"trajectory 'optimal': time_weight must be ≥ 0 [N²·m²], "
                                  f"got {time_weight}")
        if int(knots) != knots or not len(w) - 1 <= knots <= 1000:
            raise InvalidArgument(f"trajectory 'optimal': knots must be a whole number in "
                                  f"[{len(w) - 1}, 1000] (one per waypoint at least), got "
                                  f"{knots}")
        knots = int(knots)
        self.toppra = ToppraTrajectory(model, w, limits.v_max, limits.tau_max,
                                       torque_margin=margin)
        t_min = self.toppra.duration
        if tf is not None and not (np.isfinite(tf) and tf >= t_min):
            raise InvalidArgument(
                f"trajectory 'optimal': tf={tf:g} s is shorter than {t_min:.4g} s, toppra's "
                "time-optimal duration through these waypoints under the same limits: give "
                f"tf ≥ {t_min:.4g} s, or leave it out to let the energy choose")
        at = self.toppra.waypoint_times() / t_min * knots
        self.knots = _place(at, knots)
        self.problem = OptimalProblem(model, w, self.knots, knots, limits, margin)
        start = time.perf_counter()
        self.tried: dict = {}  # duration [s] → its stage-1 Solve
        soft = (self._soft(tf) if tf is not None
                else self._search(time_weight, t_min, T_MAX * t_min))
        if tf is None and not self._feasible(soft):
            raise InvalidArgument(
                f"trajectory 'optimal': no duration in [{t_min:.4g}, {T_MAX * t_min:.4g}] s "
                "took the motion through the waypoints within the limits (waypoint error "
                f"{soft.waypoint_error:.2g} rad at {soft.duration:.4g} s): give a longer tf")
        hard = self.problem.solve_hard(soft)
        if not hard.converged or hard.waypoint_error > WAYPOINT_TOL:
            raise InvalidArgument(
                f"trajectory 'optimal': no motion through the waypoints within the limits "
                f"found in tf={hard.duration:.4g} s (CSQP after {hard.iterations} iterations: "
                f"waypoint error {hard.waypoint_error:.2g} rad, dynamics gaps "
                f"{hard.gaps:.2g}, constraint violation {hard.constraint_violation:.2g}): "
                "give a longer tf" + ("" if tf is not None else ", or another time_weight"))
        self.solution, self.duration = hard, float(hard.duration)
        self.dt = hard.duration / knots
        self._table(hard)
        ratios = self.peak_ratios()
        if max(ratios.values()) > 1.0:
            worst = max(ratios, key=ratios.get)
            raise InvalidArgument(f"trajectory 'optimal': the resampled motion exceeds the "
                                  f"{worst} limits ({ratios[worst]:.4g}×): raise knots")
        seconds = time.perf_counter() - start
        same_time = energy(model, Stretched(self.toppra, self.duration))
        e = energy(model, self)
        self.info = {
            "timing": "optimal", "duration": self.duration, "time_weight": float(time_weight),
            "fixed_duration": tf is not None, "toppra_duration": t_min, "knots": knots,
            "waypoint_knots": self.knots.tolist(), "energy": e,
            "objective": e + float(time_weight) * self.duration,
            "toppra_energy": energy(model, self.toppra),
            "toppra_energy_same_time": same_time,
            "waypoint_error": hard.waypoint_error, "knot_gap": self.knot_gap,
            "torque_margin": margin, "peak_ratios": ratios,
            "search": [[float(T), s.energy if self._feasible(s) else None]
                       for T, s in sorted(self.tried.items())],
            "solver": {"seconds": seconds,
                       "fddp_iterations": int(sum(s.iterations for s in self.tried.values())),
                       "fddp_solves": len(self.tried), "csqp_iterations": hard.iterations,
                       "csqp_seconds": hard.seconds, "gaps": hard.gaps,
                       "constraint_violation": hard.constraint_violation, "kkt": hard.kkt},
        }

    # ------------------------------------------------------------------ the duration
    def _soft(self, T: float):
        """Stage 1 at T [s], warm-started from the nearest duration solved (else toppra's
        path, run in T)."""
        if T in self.tried:
            return self.tried[T]
        if self.tried:
            near = min(self.tried.values(), key=lambda s: abs(np.log(s.duration / T)))
            xs, us = time_scaled(near, T)
        else:
            xs, us = self._toppra_guess(T)
        self.tried[T] = solved = self.problem.solve_soft(T, xs, us)
        return solved

    def _toppra_guess(self, T: float):
        path = Stretched(self.toppra, T)
        s = path.sample_many(np.linspace(0.0, T, self.problem.N + 1))
        data = self.model.createData()
        us = [pin.rnea(self.model, data, s.value[i], s.derivative[i], s.second_derivative[i])
              for i in range(self.problem.N)]
        return np.c_[s.value, s.derivative], np.array(us)

    @staticmethod
    def _feasible(solve) -> bool:
        return bool(solve.converged and solve.waypoint_error <= SEARCH_WAYPOINT_TOL)

    def _search(self, weight: float, lo: float, hi: float):
        """Golden-section search of J(T) = E(T) + λ T over [lo, hi] (an infeasible T: +inf)."""
        def J(T):
            s = self._soft(T)
            return s.energy + weight * T if self._feasible(s) else np.inf

        a, b = lo, hi
        c, d = b - GOLDEN * (b - a), a + GOLDEN * (b - a)
        # from the slow end: its solve is the easy one, and warm-starts the faster ones
        jd = J(d)
        jc = J(c)
        for _ in range(SEARCH_STEPS):
            if jc <= jd:
                b, d, jd = d, c, jc
                c = b - GOLDEN * (b - a)
                jc = J(c)
            else:
                a, c, jc = c, d, jd
                d = a + GOLDEN * (b - a)
                jd = J(d)
        best = min((s for s in self.tried.values() if self._feasible(s)),
                   key=lambda s: s.energy + weight * s.duration, default=None)
        return best if best is not None else self._soft(hi)

    # ------------------------------------------------------------------ the reference
    def _table(self, solve) -> None:
        """The held controls replayed from each knot state by RK4 (module docstring): q, v, a
        at M + 1 instants of each interval; ``knot_gap`` the largest distance [rad, rad/s]
        between an interval's end and the next knot state."""
        model, data, nv = self.model, self.model.createData(), self.dim
        M = int(np.ceil(self.dt / H_FINE - 1e-9))
        self.h, self.M = self.dt / M, M
        shape = (len(solve.us), M + 1, nv)
        Q, V, A = np.zeros(shape), np.zeros(shape), np.zeros(shape)
        gap = 0.0
        for k, u in enumerate(solve.us):
            q, v = solve.xs[k, :nv].copy(), solve.xs[k, nv:].copy()
            for j in range(M + 1):
                a = pin.aba(model, data, q, v, u)
                Q[k, j], V[k, j], A[k, j] = q, v, a
                if j == M:
                    break
                q, v = _rk4(model, data, q, v, u, self.h, a)
            gap = max(gap, float(np.max(np.abs(np.r_[q, v] - solve.xs[k + 1]))))
        self._Q, self._V, self._A, self.knot_gap = Q, V, A, gap
        self._end = solve.xs[-1, :nv].copy()

    def sample_many(self, t) -> Sample:
        t = np.asarray(t, dtype=float)
        inside = np.clip(t, 0.0, self.duration)
        k = np.clip((inside // self.dt).astype(int), 0, len(self._Q) - 1)
        local = inside - k * self.dt
        j = np.clip((local // self.h).astype(int), 0, self.M - 1)
        tau = np.clip(local / self.h - j, 0.0, 1.0)
        h = self.h
        ends = np.stack([self._Q[k, j], h * self._V[k, j], h * h * self._A[k, j],
                         self._Q[k, j + 1], h * self._V[k, j + 1], h * h * self._A[k, j + 1]],
                        axis=1)  # (N, 6, dim)
        basis = _hermite(tau)
        q = np.einsum("nb,nbd->nd", basis[0], ends)
        v = np.einsum("nb,nbd->nd", basis[1], ends) / h
        a = np.einsum("nb,nbd->nd", basis[2], ends) / (h * h)
        held = (t <= 0.0) | (t >= self.duration)
        q[t >= self.duration] = self._end
        v[held], a[held] = 0.0, 0.0
        return Sample(q, v, a)

    def peak_ratios(self, samples: int = CHECK_SAMPLES) -> dict:
        """The largest |v|/v_max and |τ|/τ_max (τ = rnea) over dense samples, and the largest
        excursion beyond a position limit as a fraction of its range (0: none)."""
        from stack.trajectories.waypoints import peak_ratios

        lim = self.limits
        s = self.sample_many(np.linspace(0.0, self.duration, samples))
        ratios = peak_ratios(self.model, s.value, s.derivative, s.second_derivative,
                             lim.v_max, lim.tau_max)
        span = np.where(np.isfinite(lim.q_max - lim.q_min), lim.q_max - lim.q_min, np.inf)
        beyond = np.maximum(s.value - lim.q_max, lim.q_min - s.value).max(axis=0) / span
        ratios["position_beyond"] = float(max(0.0, np.max(beyond)))
        return ratios

    def _describe(self) -> str:
        return f"{len(self.waypoints)} waypoints, optimal, tf={self.duration:.4g} s"


def _place(at: np.ndarray, knots: int) -> np.ndarray:
    """The knots of the waypoints at (fractional) knots ``at``: rounded, first 0 and last
    ``knots``, each at least one after the one before."""
    k = np.rint(at).astype(int)
    k[0], k[-1] = 0, knots
    for i in range(1, len(k)):
        k[i] = max(k[i], k[i - 1] + 1)
    for i in range(len(k) - 2, -1, -1):
        k[i] = min(k[i], k[i + 1] - 1)
    return k


def _rk4(model, data, q, v, u, h, a1):
    """One RK4 step of (q̇, v̇) = (v, aba(q, v, u)) of h [s] from (q, v), a1 its first slope."""
    def f(qq, vv):
        return pin.aba(model, data, qq, vv, u)

    q2, v2 = q + 0.5 * h * v, v + 0.5 * h * a1
    a2 = f(q2, v2)
    q3, v3 = q + 0.5 * h * v2, v + 0.5 * h * a2
    a3 = f(q3, v3)
    q4, v4 = q + h * v3, v + h * a3
    a4 = f(q4, v4)
    return (q + h / 6.0 * (v + 2 * v2 + 2 * v3 + v4),
            v + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4))
