"""A QP as the QP laws solve it (:class:`Problem`, what tests check against the KKT
conditions) and the exact polish of a box-constrained solution (:func:`polish_box`), for
:mod:`stack.controllers.qp`."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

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
