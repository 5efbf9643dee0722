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
Pinocchio (``forwardKinematics(q, v, 0)``, then a_p = a_o + α × r + ω × (ω × r) about its
joint's origin o). This leaves out the terms from the normal turning and the witness points
sliding over the surfaces. Take a point approaching a sphere: the dropped term is
|ṗ_⊥|²/|p − c| ≥ 0, so the row is conservative there.

The laws keep their structure (:mod:`stack.controllers.qp`). The rows join the QP's
inequality rows, l ≤ C x ≤ u, with u = +inf. Where the cost's minimiser already meets them,
it is taken as before. With no pair within d_i there are no rows, and the law is the law
without collision checks.

Where the rows conflict with the other constraints, each law has a fallback:

* ``qp-resolved-rate`` caps the rows' right sides at 0 (q̇ = 0 meets them and the box).
* The torque laws' relaxed QP puts a slack on the rows as on the acceleration bounds.
* The torque laws' last resorts, the torque rows alone and then the clipped minimiser, drop
  the rows.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from stack.controllers.qp_problem import Problem, active_count, is_solved

INFLUENCE = 0.05  # [m]: d_i − d_s, how far beyond the safety margin a pair gets a row
XI = 0.25  # [m/s]: the velocity damper's approach speed at d_i (ξ/(d_i − d_s) = 5 1/s)
A_BRAKE = 1.0  # [m/s²]: the approach deceleration the braking term assumes
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a × b of (m, 3) arrays."""
    return np.stack((a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), axis=1)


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
        self._joints = np.array(collision.joints, dtype=int).reshape(-1, 2)
        model = collision.model
        self._zero = np.zeros(model.nv)
        self._kin = np.zeros((model.njoints, 4, 3))  # per joint: o, a_o, α, ω (world axes)
        self.counts: list[int] = []  # the rows of each step

    def reset(self) -> None:
        self.counts = []

    def settings(self) -> dict:
        """What the rows assume, for summary.json's solver record."""
        return {"influence_distance": self.d_i, "margin": self.margin, "xi": self.xi,
                "a_brake": self.a_brake}

    def summary(self) -> dict:
        counts = np.asarray(self.counts, dtype=int)
        return {**self.settings(), "steps_with_rows": int(np.count_nonzero(counts)),
                "max_rows": int(counts.max()) if len(counts) else 0}

    def _rows(self, q: np.ndarray):
        rows = self.collision.rows(q, self.d_i)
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
        rows = self._rows(q)
        if rows is None:
            return None
        lo = distance_bound(rows.d, rows.J @ v, dt, self.margin, self.a_brake)
        return rows.J, lo - self.drift(q, v, rows.index, rows.n)

    def drift(self, q: np.ndarray, v: np.ndarray, index: np.ndarray, n: np.ndarray
              ) -> np.ndarray:
        """J̇_d v [m/s²] of the pairs ``index`` (normals ``n``) at (q, v): n · (a_b − a_a) of
        the witness points fixed on their bodies, at a = 0 (the module docstring). Reads the
        witness points of the collision's last distances, at this q."""
        c = self.collision
        model, data = c.model, c.data
        ends = c.witnesses(index)
        pin.forwardKinematics(model, data, q, v, self._zero)
        joints = self._joints[index]
        kin = self._kin
        for j in set(joints.ravel().tolist()) - {0}:
            kin[j, 0] = data.oMi[j].translation
            kin[j, 1] = pin.getClassicalAcceleration(model, data, j, LWA).linear
            kin[j, 2] = pin.getAcceleration(model, data, j, LWA).angular
            kin[j, 3] = pin.getVelocity(model, data, j, LWA).angular
        out = np.zeros(len(index))
        for side, sign in ((0, -1.0), (1, 1.0)):
            o, a_o, alpha, omega = np.moveaxis(kin[joints[:, side]], 1, 0)  # zero: the world
            r = ends[side] - o
            # n · (a_o + α × r + ω × (ω × r)) = n·a_o + α·(r × n) + (ω·r)(ω·n) − |ω|² (r·n)
            dot = np.einsum
            out += sign * (dot("mi,mi->m", n, a_o) + dot("mi,mi->m", alpha, _cross(r, n))
                           + dot("mi,mi->m", omega, r) * dot("mi,mi->m", omega, n)
                           - dot("mi,mi->m", omega, omega) * dot("mi,mi->m", r, n))
        return out


def distance_bound(d: np.ndarray, d_dot: np.ndarray, dt: float, margin: float, a_brake: float
                   ) -> np.ndarray:
    """d̈_lo [m/s²]: the lower acceleration bound of
    :func:`~stack.model.limits.exact_acceleration_bounds` for "joints" at d [m] with rates
    ḋ [m/s], the one limit d ≥ ``margin`` [m] and braking deceleration ``a_brake`` [m/s²] (no
    upper or velocity limit, so no conflict): the larger of the position bound over the period
    and the braking (viability) bound, the latter capped at stopping within the period. Its
    terms only (``tests/test_avoidance.py`` holds it to that function)."""
    dt2 = dt * dt
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        stop = -d_dot / dt
        room = d - margin
        lo_end = -2.0 * (room + dt * d_dot) / dt2
        turn = np.where(room > 0, d_dot * d_dot / (2.0 * room), 0.0)
        position = np.where((d_dot < 0) & (lo_end >= stop), np.maximum(turn, stop), lo_end)
        b = 2.0 * dt * d_dot - a_brake * dt2
        c = d_dot * d_dot - 2.0 * a_brake * (room + dt * d_dot)
        disc = b * b - 4.0 * dt2 * c
        braking = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * dt2), stop)
    return np.maximum(position, np.minimum(braking, stop))


def stack_rows(M, l, u, C, lower):
    """The torque rows l ≤ M a ≤ u and the collision rows C a ≥ ``lower`` as one block."""
    return (np.vstack((M, C)), np.concatenate((l, lower)),
            np.concatenate((u, np.full(len(lower), np.inf))))


def rate_with_rows(law, t, H, g, lo, hi, qdot, C, c_lo, start: float) -> np.ndarray:
    """``qp-resolved-rate``'s step with the velocity damper's rows C q̇ ≥ c_lo: its QP
    (:meth:`~stack.controllers.qp.QPResolvedRate.compute`: cost ½ q̇ᵀHq̇ + gᵀq̇, box lo ≤ q̇ ≤ hi,
    the cost's minimiser ``qdot``) with the rows. Where ProxQP fails, once more with c_lo capped
    at 0 (status 2: q̇ = 0 then meets the rows, and the box where q is inside its limits); where
    that fails too, the clipped minimiser if it meets the rows, else the box's point nearest a
    stop (status 4). Records the step in the law's record as its own QP does."""
    c_hi = np.full(len(c_lo), np.inf)
    if (lo - qdot).max() <= 0 and (qdot - hi).max() <= 0 and (C @ qdot - c_lo).min() >= 0:
        law._record.append((0, 0, 0, (time.perf_counter() - start) * 1e6))
        law.last = Problem(H, g, None, None, C, c_lo, c_hi, lo, hi, qdot, None, None)
        law.solved = []
        return qdot
    qp, code = law._sized_qp(len(g), 0, len(c_lo)), 1
    problem, status, iterations = qp.solve(H, g, None, None, C, c_lo, c_hi, lo, hi)
    if not is_solved(status):
        code = 2
        problem, status, iterations = qp.solve(H, g, None, None, C, np.minimum(c_lo, 0.0), c_hi,
                                               lo, hi)
    law.solved = [problem]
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
