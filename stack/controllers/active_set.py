"""The QPs with collision rows, solved exactly by the dual active-set method of Goldfarb and
Idnani (1983): ``quadprog`` here, its C++ twin eiquadprog (``EiquadprogFast``) in the kernels
(``kernels/active_set.cpp``).

The method starts at the cost's minimiser and adds the most violated constraint, one at a
time, dropping those whose multipliers would turn negative, until every constraint holds: its
answer is the QP's solution to rounding, or the verdict that the rows have no feasible point.
These QPs are small (7 variables, a few active rows) and start near their answer (the
minimiser breaks a row or two), so the method takes a few µs where ProxQP took 40–70 µs.
ProxQP's answers also stopped short of the optimum along a redundant arm's weak posture
direction (its curvature ε = 1e-6 tr(JᵀJ)): on the collision-row QPs of obstacle-panda-circle
under ``qp-inverse-dynamics``, replayed, 38 % of its solutions were more than 1e-6 rad/s² from
this method's, by up to 4.9e2, with a cost up to 0.073 higher; this method's was never higher
than ProxQP's by more than 5e-10 (measured). The QPs without collision rows stay on ProxQP
(:mod:`stack.controllers.dense_qp`), and so do the torque laws' relaxed QP and fallbacks.
"""

from __future__ import annotations

import numpy as np

from stack.controllers.qp_problem import Problem

# its statuses (qp_problem.is_solved reads them); FAILED: a QP it could not take (a cost that
# is not positive definite, or not finite)
SOLVED, INFEASIBLE, FAILED = "SOLVED", "INFEASIBLE", "FAILED"


def solve_with_rows(H, g, C, l, u, lb, ub) -> tuple[Problem | None, str, int]:
    """min ½ xᵀHx + gᵀx s.t. l ≤ C x ≤ u, lb ≤ x ≤ ub (H positive definite; infinite bounds
    are no constraint), as :meth:`~stack.controllers.dense_qp.DenseQP.solve` returns it: (the
    problem with its solution x and multipliers z in ProxQP's convention, H x + g + [C; I]ᵀ z
    = 0, z > 0 at an upper bound and < 0 at a lower one; SOLVED; the active-set iterations),
    or (None, INFEASIBLE, 0) where the constraints have no feasible point, (None, FAILED, 0)
    where the QP is not one it can take (then the caller's fallbacks run, as after a failed
    ProxQP solve)."""
    import quadprog

    n = len(g)
    G = np.vstack((C, np.eye(n)))
    lo, hi = np.concatenate((l, lb)), np.concatenate((u, ub))
    low, high = np.isfinite(lo), np.isfinite(hi)
    # quadprog's form: min ½ xᵀHx − aᵀx s.t. Aᵀx ≥ b, its multipliers λ ≥ 0 with H x − a = A λ
    A = np.vstack((G[low], -G[high])).T
    b = np.concatenate((lo[low], -hi[high]))
    try:
        x, _, _, iterations, lam, _ = quadprog.solve_qp(H, -g, A, b, 0)
    except ValueError as e:  # "constraints are inconsistent, no solution", or H not definite
        return None, INFEASIBLE if "inconsistent" in str(e) else FAILED, 0
    if not np.all(np.isfinite(x)):
        return None, FAILED, 0
    z = np.zeros(len(lo))
    k = int(np.count_nonzero(low))
    z[low] -= lam[:k]
    z[high] += lam[k:]
    return Problem(H, g, None, None, C, l, u, lb, ub, x, None, z), SOLVED, int(iterations[0])
