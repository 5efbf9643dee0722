"""Collision avoidance as rows of the QP laws' problems (issue 29, point 3; docs/obstacles.md).

The rows cover the pairs of :class:`~stack.collision.distance.Collision` (the arm against
itself and the world's obstacles) whose signed distance d [m] is below the influence distance
d_i = d_s + :data:`INFLUENCE`, d_s the run's safety margin (``--safety-margin``, 0.01 m unless
given). Each such pair has its rate ḋ = J_d v (``Collision.rows``).

``qp-resolved-rate`` (decision variable q̇ [rad/s]): the velocity damper of Faverjon and
Tournassoud (1987), as mink's ``CollisionAvoidanceLimit`` writes it,

    J_d q̇ ≥ −ξ (d − d_s)/(d_i − d_s),      ξ = :data:`XI` [m/s].

The approach speed allowed falls linearly from ξ at d_i to 0 at d_s. With q̇ held over a period
dt, d⁺ − d_s ≥ (1 − ξ dt/(d_i − d_s)) (d − d_s) to first order: d_s is approached
geometrically and never crossed while ξ dt < d_i − d_s (2.5 mm against 50 mm at dt = 0.01 s).
Inside the margin the right side is positive and the row pushes the pair back out.

``qp-inverse-dynamics`` and ``qp-computed-torque`` (decision variable a [rad/s²]): the
acceleration form. The distance is treated as one more joint with a lower position limit,
d ≥ d_s, and the same discrete-time bounds as the joint limits
(:func:`distance_bound`: the lower side of
:func:`~stack.model.limits.exact_acceleration_bounds`, after Del Prete, RA-L 2018). With d̈
held over the period (d⁺ = d + dt ḋ + ½ dt² d̈, ḋ⁺ = ḋ + dt d̈), d̈ must keep

* d ≥ d_s over the whole period (also where ḋ changes sign within it), and
* the braking term: from the next state the pair can still stop before d_s with an approach
  deceleration of at most a_b = :data:`A_BRAKE` [m/s²], −ḋ⁺ ≤ sqrt(2 a_b (d⁺ − d_s)).
  This is a quadratic inequality in d̈; its root is the bound.

That bound is d̈_lo(d, ḋ). With d̈ = J_d a + J̇_d v, the row is

    J_d a ≥ d̈_lo(d, ḋ) − J̇_d v.

J̇_d v is the normal component of the witness points' relative acceleration at a = 0. Each
witness point is taken as a point fixed on its body, and its classical acceleration comes from
Pinocchio's joint Jacobians and their rate (``computeJointJacobiansTimeVariation``: the body's
spatial velocity (v_o, ω) = J v and its rate (a_o, α) = J̇ v at the world's origin, then
p̈ = a_o + α × p + ω × (v_o + ω × p); :mod:`stack.collision.distance`). This leaves out the
terms from the normal turning and the witness points sliding over the surfaces. Take a point
approaching a sphere: the dropped term is |ṗ_⊥|²/|p − c| ≥ 0, so the row is conservative there.

The laws keep their structure (:mod:`stack.controllers.qp`); the torque laws' compiled kernels
(``kernels/qp_laws.cpp``) hold the same rows, :func:`distance_bound` and fallbacks in C++.
The rows join the QP's inequality rows, l ≤ C x ≤ u, with u = +inf. Where the cost's
minimiser already meets them, it is taken as before. With no pair within d_i there are no
rows, and the law is the law without collision checks.

Where the rows conflict with the other constraints, each law has a fallback:

* ``qp-resolved-rate`` caps the rows' right sides at 0 (q̇ = 0 meets them and the box).
* The torque laws' relaxed QP puts a slack on the rows as on the acceleration bounds.
* The torque laws' last resorts, the torque rows alone and then the clipped minimiser, drop
  the rows.
"""

from __future__ import annotations

import math
import time

import numpy as np

from stack.controllers.active_set import solve_with_rows
from stack.controllers.qp_problem import Problem, active_count, is_solved

INFLUENCE = 0.05  # [m]: d_i − d_s, how far beyond the safety margin a pair gets a row
XI = 0.25  # [m/s]: the velocity damper's approach speed at d_i (ξ/(d_i − d_s) = 5 1/s)
A_BRAKE = 1.0  # [m/s²]: the approach deceleration the braking term assumes


class Avoidance:
    """A QP law's collision rows (the module docstring), on its own copy of the run's pairs.

    Parameters
    ----------
    collision : a :class:`~stack.collision.distance.Collision` (the law's own: ``copy()``).
    influence : d_i − d_s [m].
    xi : ξ [m/s], the velocity damper's approach speed at d_i.
    a_brake : a_b [m/s²], the approach deceleration of the torque laws' braking term.
    """

    def __init__(self, collision, influence: float = INFLUENCE, xi: float = XI,
                 a_brake: float = A_BRAKE):
        self.collision = collision
        self.margin = float(collision.margin)
        self.influence, self.xi, self.a_brake = float(influence), float(xi), float(a_brake)
        self.d_i = self.margin + self.influence
        self.counts: list[int] = []  # the rows of each step (of the Python body's steps)

    def reset(self) -> None:
        self.counts = []

    def settings(self) -> dict:
        """What the rows assume, for summary.json's solver record."""
        return {"influence_distance": self.d_i, "margin": self.margin, "xi": self.xi,
                "a_brake": self.a_brake}

    def kernel_params(self) -> dict:
        """The rows for a torque law's kernel (``read_qp`` in kernels/qp_laws.cpp): the
        Collision's compiled rows and the objects they are computed on, d_i, d_s and a_b;
        nothing where the rows have no kernel (then the law has none either)."""
        c = self.collision
        if c.kernel is None:
            return {}
        return {"collision": {"rows": c.kernel, "data": c.data, "geom": c.geom,
                              "gdata": c.gdata, "influence": self.d_i, "margin": self.margin,
                              "a_brake": self.a_brake}}

    def summary(self, counts=None) -> dict:
        """The settings, the steps with rows and the most rows of a step, from ``counts`` (the
        rows of each step: its law's :meth:`~stack.controllers.qp.QPLaw.row_counts`; else
        this object's own)."""
        counts = np.asarray(self.counts if counts is None else counts, dtype=int)
        return {**self.settings(), "steps_with_rows": int(np.count_nonzero(counts)),
                "max_rows": int(counts.max()) if len(counts) else 0}

    def _rows(self, q: np.ndarray, v: np.ndarray | None = None):
        rows = self.collision.rows(q, self.d_i, v)
        self.counts.append(len(rows.d))
        return rows if len(rows.d) else None

    def velocity_rows(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(C, l) of the velocity damper, C q̇ ≥ l [m/s]; None with no pair within d_i."""
        rows = self._rows(q)
        if rows is None:
            return None
        return rows.J, -self.xi * (rows.d - self.margin) / self.influence

    def acceleration_rows(self, q: np.ndarray, v: np.ndarray, dt: float
                          ) -> tuple[np.ndarray, np.ndarray] | None:
        """(C, l) of the acceleration form, C a ≥ l [m/s²]; None with no pair within d_i."""
        rows = self._rows(q, v)
        if rows is None:
            return None
        lo = distance_bound(rows.d, rows.d_dot, dt, self.margin, self.a_brake)
        return rows.J, lo - rows.drift

    def drift(self, q: np.ndarray, v: np.ndarray, index: np.ndarray, n: np.ndarray
              ) -> np.ndarray:
        """J̇_d v [m/s²] of the pairs ``index`` (normals ``n``) at (q, v): n · (a_b − a_a) of
        the witness points fixed on their bodies, at a = 0 (the module docstring;
        :meth:`~stack.collision.distance.Collision.drift`). Reads the witness points of the
        collision's last distances, at this q."""
        return self.collision.drift(q, v, index, n)


def distance_bound(d: np.ndarray, d_dot: np.ndarray, dt: float, margin: float, a_brake: float
                   ) -> np.ndarray:
    """d̈_lo [m/s²]: the lower acceleration bound of
    :func:`~stack.model.limits.exact_acceleration_bounds` for "joints" at d [m] with rates
    ḋ [m/s], the one limit d ≥ ``margin`` [m] and braking deceleration ``a_brake`` [m/s²] (no
    upper or velocity limit, so no conflict): the larger of the position bound over the period
    and the braking (viability) bound, the latter capped at stopping within the period. Its
    terms only (``tests/test_avoidance.py`` holds it to that function)."""
    dt2 = dt * dt
    out = []
    # a loop over the rows: a step has a few, and NumPy's per-call cost is more than the
    # arithmetic (~35 calls; ~10 µs for 5 rows this way against ~40 µs, measured)
    for x, s in zip(np.asarray(d, dtype=float).tolist(), np.asarray(d_dot, dtype=float).tolist()):
        stop = -s / dt
        room = x - margin
        lo_end = -2.0 * (room + dt * s) / dt2
        if s < 0 and lo_end >= stop:  # the turn within the period: its lowest point at d_s
            position = max(s * s / (2.0 * room) if room > 0 else 0.0, stop)
        else:
            position = lo_end
        b = 2.0 * dt * s - a_brake * dt2
        c = s * s - 2.0 * a_brake * (room + dt * s)
        disc = b * b - 4.0 * dt2 * c
        braking = (-b - math.sqrt(disc)) / (2.0 * dt2) if disc >= 0 else stop
        out.append(max(position, min(braking, stop)))
    return np.array(out)


def stack_rows(M, l, u, C, lower):
    """The torque rows l ≤ M a ≤ u and the collision rows C a ≥ ``lower`` as one block."""
    return (np.vstack((M, C)), np.concatenate((l, lower)),
            np.concatenate((u, np.full(len(lower), np.inf))))


def rate_with_rows(law, t, H, g, lo, hi, qdot, C, c_lo, start: float) -> np.ndarray:
    """``qp-resolved-rate``'s step with the velocity damper's rows C q̇ ≥ c_lo: its QP
    (:meth:`~stack.controllers.qp.QPResolvedRate.compute`: cost ½ q̇ᵀHq̇ + gᵀq̇, box lo ≤ q̇ ≤ hi,
    the cost's minimiser ``qdot``) with the rows, solved by the active-set method
    (:mod:`stack.controllers.active_set`). Where the rows and the box have no common point, once
    more with c_lo capped at 0 (status 2: q̇ = 0 then meets the rows, and the box where q is
    inside its limits); where that has none either, the clipped minimiser if it meets the rows,
    else the box's point nearest a stop (status 4). Records the step in the law's record as its
    own QP does."""
    c_hi = np.full(len(c_lo), np.inf)
    if (lo - qdot).max() <= 0 and (qdot - hi).max() <= 0 and (C @ qdot - c_lo).min() >= 0:
        law._record.append((0, 0, 0, (time.perf_counter() - start) * 1e6))
        law.last = Problem(H, g, None, None, C, c_lo, c_hi, lo, hi, qdot, None, None)
        law.solved = []
        return qdot
    code = 1  # (exactly, by the active-set method: stack.controllers.active_set)
    problem, status, iterations = solve_with_rows(H, g, C, c_lo, c_hi, lo, hi)
    if not is_solved(status):
        code = 2
        problem, status, iterations = solve_with_rows(H, g, C, np.minimum(c_lo, 0.0), c_hi, lo,
                                                      hi)
    law.solved = [] if problem is None else [problem]
    if not is_solved(status):
        if not np.all(np.isfinite(qdot)):
            raise law._fail(t, status, iterations)
        law._record.append((4, iterations, 0, (time.perf_counter() - start) * 1e6))
        law.last = None
        clipped = np.clip(qdot, lo, hi)
        return clipped if (C @ clipped - c_lo).min() >= 0 else np.clip(0.0 * qdot, lo, hi)
    law._record.append((code, iterations, active_count(problem),
                        (time.perf_counter() - start) * 1e6))
    law.last = problem if code == 1 else None
    return np.clip(problem.x, lo, hi)


def avoidance_options(spec, collision) -> dict:
    """The constructor option that gives a registered QP law (``avoids_collisions``) its own
    copy of the run's collision pairs; none for any other law, or without collision checks."""
    if collision is None or spec.plugin is not None or not getattr(
            spec.cls, "avoids_collisions", False):
        return {}
    return {"collision": collision.copy()}
