"""A QP as the QP laws solve it (:class:`Problem`, what tests check against the KKT
conditions), the exact polish of a box-constrained solution (:func:`polish_box`), the torque
laws' relaxed QP (:func:`relaxed_problem`), and the small helpers of
:mod:`stack.controllers.qp` (a near-singular task's damping, ProxQP's status, the active
rows)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from stack.task_space import RCOND

ACTIVE_TOL = 1e-9  # a multiplier above this marks an active constraint


class Problem(NamedTuple):
    """One QP as solved: min ½ xᵀHx + gᵀx s.t. A x = b, l ≤ C x ≤ u, lb ≤ x ≤ ub (None: no
    such rows), its solution x and multipliers y (equalities) and z (rows of C, then the box;
    None where the cost's minimiser was feasible: all zero). Tests check it against the KKT
    conditions, independently of the solver."""

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray | None
    b: np.ndarray | None
    C: np.ndarray | None
    l: np.ndarray | None
    u: np.ndarray | None
    lb: np.ndarray
    ub: np.ndarray
    x: np.ndarray
    y: np.ndarray | None
    z: np.ndarray | None


def polish_box(H: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, x: np.ndarray,
               z: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The exact minimiser of ½ xᵀHx + gᵀx on lo ≤ x ≤ hi, given ProxQP's solution ``x`` and
    box multipliers ``z``: its active set (entries on or beyond a bound, or with a multiplier)
    fixed, the rest from H_ff x_f = −g_f − H_fa x_a.
    Returns (x, box multipliers z) when that point is feasible and its multipliers have the
    right signs (z > 0 at an upper, < 0 at a lower bound), else None (keep ProxQP's).

    ProxQP stops on KKT residuals of EPS_ABS; where the cost's curvature is only the damping
    (self-motion, λ = 1e-6) that leaves x up to EPS_ABS/λ ≈ 1e-4 from the minimiser, which
    a warm start then carries along a run."""
    tol = 1e-9 * max(1.0, float(np.max(np.abs(x))))
    upper = (x >= hi - tol) | (z > ACTIVE_TOL)
    lower = ((x <= lo + tol) | (z < -ACTIVE_TOL)) & ~upper
    fixed = upper | lower
    out = np.where(upper, hi, np.where(lower, lo, x))
    free = ~fixed
    if free.any():
        rhs = -g[free] - H[np.ix_(free, fixed)] @ out[fixed]
        out[free] = np.linalg.solve(H[np.ix_(free, free)], rhs)
    z = -(H @ out + g)  # stationarity: H x + g + z = 0
    z[free] = 0.0
    ok = (np.all(out[free] >= lo[free] - tol) and np.all(out[free] <= hi[free] + tol)
          and np.all(z[upper & ~lower] >= -tol) and np.all(z[lower & ~upper] <= tol))
    return (out, z) if ok else None


def singular_damping(JJt: np.ndarray) -> float:
    """μ added near a singular configuration, as :func:`~stack.task_space.damped_inverse_spd`
    damps J Jᵀ (given): 0 while its smallest eigenvalue w is above RCOND·w_max, else
    (1 − (w/threshold)²)·threshold (bounded accelerations at the singularity)."""
    w = np.linalg.eigvalsh(JJt)
    threshold = RCOND * max(w[-1], np.finfo(float).tiny)
    return 0.0 if w[0] >= threshold else (1.0 - (max(w[0], 0.0) / threshold) ** 2) * threshold


def is_solved(status: str) -> bool:
    """ProxQP's status, or the active-set method's (:mod:`stack.controllers.active_set`)."""
    return status in ("PROXQP_SOLVED", "SOLVED")


def active_count(problem: Problem) -> int:
    return int(np.count_nonzero(np.abs(problem.z) > ACTIVE_TOL))


def relaxed_problem(H, g, M, l, u, lb, ub, C, lower, w_slack: float, w_quadratic: float):
    """The torque laws' relaxed QP as (H, g, A, b, C, l, u, lb, ub), variables [a, s, s_d]:
    l ≤ M a ≤ u (the torque rows, hard), lb − s ≤ a ≤ ub + s, C a + s_d ≥ ``lower`` (collision
    rows, :mod:`stack.controllers.avoidance`; C may have none), s, s_d ≥ 0; cost + w_slack
    (Σs + Σs_d) + ½ w_quadratic ‖(s, s_d)‖² (strictly convex)."""
    nv, m = len(g), len(lower)
    k = nv + m  # slacks
    H2 = np.zeros((nv + k, nv + k))
    H2[:nv, :nv] = H
    H2[nv:, nv:] = np.eye(k) * w_quadratic
    C2 = np.zeros((3 * nv + m, nv + k))
    eye = np.eye(nv)
    C2[:nv, :nv] = M
    C2[nv:3 * nv, :nv] = np.vstack((eye, eye))
    C2[nv:3 * nv, nv:2 * nv] = np.vstack((-eye, eye))
    C2[3 * nv:, :nv] = C
    C2[3 * nv:, 2 * nv:] = np.eye(m)
    inf = np.full(nv, np.inf)
    l2 = np.concatenate((l, -inf, lb, lower))
    u2 = np.concatenate((u, ub, inf, np.full(m, np.inf)))
    lb2 = np.concatenate((-inf, np.zeros(k)))
    return (H2, np.concatenate((g, np.full(k, w_slack))), None, None, C2, l2, u2, lb2,
            np.full(nv + k, np.inf))
