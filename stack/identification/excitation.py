"""Excitation trajectories for identification: a finite Fourier series per joint (Swevers et
al., "Optimal robot excitation and identification", IEEE TRA 1997), its coefficients chosen for
the condition number of the base regressor inside the joint limits.

q_i(t) = q0_i + Σ_{l=1..L} [a_il / (l ω) sin(l ω t) − b_il / (l ω) cos(l ω t)] + c_i, with
ω = 2π / period [rad/s] and c_i = Σ_l b_il / (l ω), so that q(0) = q0. The series is periodic,
with analytic velocity and acceleration.
"""

from __future__ import annotations

import numpy as np

from stack.errors import InvalidArgument
from stack.trajectories.base import Sample, Trajectory

__all__ = ["FourierExcitation", "optimise_excitation"]

DENSE = 4000  # points of a period where the optimised series is checked against the limits


class FourierExcitation(Trajectory):
    """The series above: ``q0`` (nv,) [rad], ``a`` and ``b`` (nv, L) [rad/s], ``period`` [s]."""

    def __init__(self, q0, a, b, period: float):
        self.q0 = np.asarray(q0, dtype=float)
        self.a = np.atleast_2d(np.asarray(a, dtype=float))
        self.b = np.atleast_2d(np.asarray(b, dtype=float))
        if self.a.shape != self.b.shape or self.a.shape[0] != self.q0.size:
            raise InvalidArgument(f"Fourier coefficients a, b must both be (nv, L) with nv = "
                                  f"{self.q0.size}, got {self.a.shape} and {self.b.shape}")
        if not period > 0:
            raise InvalidArgument(f"the excitation period must be positive [s], got {period}")
        self.period = float(period)
        self.dim = self.q0.size
        self.duration = None  # periodic: defined for every t
        self.omega = 2.0 * np.pi / self.period
        self.harmonics = np.arange(1, self.a.shape[1] + 1)

    def sample_many(self, t) -> Sample:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w = self.omega * self.harmonics  # (L,)
        phase = np.outer(t, w)  # (N, L)
        s, c = np.sin(phase), np.cos(phase)
        a, b = self.a, self.b
        q = self.q0 + (s / w) @ a.T - (c / w) @ b.T + np.sum(b / w, axis=1)
        v = c @ a.T + s @ b.T
        acc = -(s * w) @ a.T + (c * w) @ b.T
        return Sample(q, v, acc)

    def _describe(self) -> str:
        return f"{self.a.shape[1]} harmonics, period {self.period:g} s"

    def coefficients(self) -> np.ndarray:
        return np.concatenate([self.a.ravel(), self.b.ravel()])


def optimise_excitation(robot, limits, base_columns, *, harmonics: int = 5, period: float = 10.0,
                        samples: int = 80, seed: int = 0, maxiter: int = 60, q0=None,
                        margin: float = 0.1, a_max: float = 5.0, friction: bool = True):
    """A :class:`FourierExcitation` about ``q0`` (default home) whose base regressor (the
    columns ``base_columns`` of the stacked regressor, with friction columns when
    ``friction``) at ``samples`` points of one period has a small condition number, while
    every joint stays ``margin`` [rad] inside its position limits (home ± π where there are
    none), under its velocity limit [rad/s] (``limits.v_max``; 2 rad/s where none) and under
    ``a_max`` [rad/s²]. SLSQP (scipy) from a random start of seed ``seed``, the limits imposed
    at the ``samples`` points; the result is then checked at :data:`DENSE` points and shrunk
    about q0 (all coefficients × 0.99 at a time) until it keeps them there too.

    Returns (excitation, info) with info = {"condition", "start_condition", "iterations",
    "success", "feasible"} (condition numbers of the column-scaled base regressor).
    """
    from scipy.optimize import minimize

    from stack.identification.regressor import regressor_rows

    nv = robot.nv
    q0 = robot.home.copy() if q0 is None else np.asarray(q0, dtype=float)
    lo = np.where(np.isfinite(limits.q_min), limits.q_min, q0 - np.pi) + margin
    hi = np.where(np.isfinite(limits.q_max), limits.q_max, q0 + np.pi) - margin
    if np.any(q0 <= lo) or np.any(q0 >= hi):
        raise InvalidArgument("the excitation's centre q0 must lie inside the joint limits "
                              "less the margin")
    v_max = np.where(np.isfinite(limits.v_max), limits.v_max, 2.0)
    t = np.linspace(0.0, period, samples, endpoint=False)
    shape = (nv, harmonics)

    def excitation(x):
        return FourierExcitation(q0, x[: nv * harmonics].reshape(shape),
                                 x[nv * harmonics:].reshape(shape), period)

    def condition(x):
        s = excitation(x).sample_many(t)
        W = regressor_rows(robot.model, s.value, s.derivative, s.second_derivative,
                           friction=friction)[:, base_columns]
        sv = np.linalg.svd(W / np.maximum(np.linalg.norm(W, axis=0), 1e-12),
                           compute_uv=False)
        return float(np.log(sv[0] / max(sv[-1], 1e-300)))

    def constraints(x, times=t):
        s = excitation(x).sample_many(times)
        return np.concatenate([(s.value - lo).ravel(), (hi - s.value).ravel(),
                               (v_max - np.abs(s.derivative)).ravel(),
                               (a_max - np.abs(s.second_derivative)).ravel()])

    rng = np.random.default_rng(seed)
    scale = 0.2 * np.minimum(v_max, (hi - lo) * 2 * np.pi / period / harmonics)
    x0 = rng.normal(0.0, 1.0, 2 * nv * harmonics) * np.tile(np.repeat(scale, harmonics), 2) \
        / harmonics
    for _ in range(20):  # shrink a start that leaves the limits
        if np.all(constraints(x0) >= 0):
            break
        x0 *= 0.7
    result = minimize(condition, x0, method="SLSQP",
                      constraints=[{"type": "ineq", "fun": constraints}],
                      options={"maxiter": maxiter, "ftol": 1e-6})
    feasible = bool(np.all(constraints(result.x) >= -1e-9))
    x = result.x if feasible else x0  # (an infeasible end keeps the feasible start)
    dense = np.linspace(0.0, period, DENSE, endpoint=False)
    while not np.all(constraints(x, dense) >= 0):  # between the samples too
        x = 0.99 * x
    return excitation(x), {"condition": float(np.exp(condition(x))),
                           "start_condition": float(np.exp(condition(x0))),
                           "iterations": int(result.nit), "success": bool(result.success),
                           "feasible": feasible}
