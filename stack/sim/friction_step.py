"""Joint friction integrated implicitly: one backward-Euler step of the friction alone.

After the rigid velocity step (v* = v + dt·a(q, v, τ) without friction: semi-implicit Euler
or the report's scheme, :func:`stack.sim.integrators.step_of`), the joint velocities become

    v⁺ = argmin_u ½ (u − v*)ᵀ M (u − v*) + dt (½ uᵀ B u + Σ c_i |u_i|)

with M = M(q), B = diag(b) viscous [N·m·s/rad] and c Coulomb [N·m]. Its optimality condition,
M (v⁺ − v*) = −dt B v⁺ − f with f_i ∈ dt c_i ∂|v⁺_i|, is backward Euler on
M v̇ = −B v − c sign(v) with sign(0) the whole interval [−1, 1]. So a joint whose stopping
impulse is within dt c_i sticks (v⁺_i = 0 exactly: stiction), and the step is stable for any
stiffness: explicit integration of b v needs dt < 2 / λ_max(M⁻¹B), 0.14 ms on xArm7's wrist
(λ = 1.4e4 1/s). First order in dt, as the schemes it joins.

The friction impulse f solves the dual, a box QP: min ½ fᵀ A⁻¹ f − u₀ᵀ f, |f_i| ≤ dt c_i,
A = M + dt B, u₀ = A⁻¹ M v; then v⁺ = u₀ − A⁻¹ f. Tried first: every joint sliding on in its
direction (f_i = dt c_i sign(u₀_i)), which holds on most steps of a moving arm; else a
primal-dual active set method (exact when it settles: a few linear solves), and should it not
settle, ProxQP (:class:`~stack.controllers.qp.DenseQP`) polished on its active set
(:func:`~stack.controllers.qp.polish_box`). (ProxQP alone is not enough: on a light link the
dual's Hessian A⁻¹ spans 1e3 and more, and a solve it reports as converged can leave a sliding
joint's impulse 1 % inside its bound.)
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve


class FrictionStep:
    """The implicit friction step of one plant (b, c per joint); keeps its QP warm."""

    def __init__(self, b: np.ndarray, c: np.ndarray):
        self.b, self.c = np.asarray(b, dtype=float), np.asarray(c, dtype=float)
        self._coulomb = np.flatnonzero(self.c > 0)  # the joints with a Coulomb term
        self._qp = None

    def __call__(self, M: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
        """v⁺ from v [rad/s] under the mass matrix M [kg·m²] over dt [s]. A v that is not
        finite is returned as it is (the simulator reports the divergence)."""
        if not np.all(np.isfinite(v)):
            return v
        A = M.copy()
        A.flat[:: len(v) + 1] += dt * self.b
        factor = cho_factor(A)
        u0 = cho_solve(factor, M @ v)
        limit = dt * self.c
        if not len(self._coulomb):
            return u0
        sliding = np.sign(u0)
        u = u0 - cho_solve(factor, limit * sliding)
        if np.array_equal(np.sign(u[self._coulomb]), sliding[self._coulomb]) and np.all(
                sliding[self._coulomb] != 0):
            return u
        f, exact = self.impulse(cho_solve(factor, np.eye(len(v))), u0, limit)
        u = u0 - cho_solve(factor, f)
        if exact:  # a joint whose impulse is inside its bound sticks: v⁺_i = 0 exactly
            stuck = self._coulomb[np.abs(f[self._coulomb]) < limit[self._coulomb]]
            u[stuck] = 0.0
        return u

    def impulse(self, A_inv: np.ndarray, u0: np.ndarray, limit: np.ndarray
                ) -> tuple[np.ndarray, bool]:
        """(f, exact): f = argmin ½ fᵀ A⁻¹ f − u₀ᵀ f on |f| ≤ limit (the dual above), over the
        joints with a Coulomb term (the others have f = 0). Solved by a primal-dual active
        set (each iteration one linear solve on the sticking joints; exact when its sets
        settle, checked against the optimality conditions), else ProxQP polished on its
        active set; ``exact`` False when neither settles (ProxQP's answer, clipped)."""
        S = self._coulomb
        H = A_inv[np.ix_(S, S)]
        H = 0.5 * (H + H.T)
        g, hi = -u0[S], limit[S]
        f = _active_set_box(H, g, hi)
        exact = f is not None
        if f is None:
            f, exact = self._proxqp(H, g, hi)
        out = np.zeros(len(u0))
        out[S] = f
        return out, exact

    def _proxqp(self, H, g, hi) -> tuple[np.ndarray, bool]:
        from stack.controllers.qp import DenseQP, polish_box

        if self._qp is None:
            self._qp = DenseQP(len(g), 0, 0)
        problem, status, _ = self._qp.solve(H, g, None, None, None, None, None, -hi, hi)
        polished = None
        if status == "PROXQP_SOLVED":
            polished = polish_box(H, g, -hi, hi, problem.x, problem.z)
        x = problem.x if polished is None else polished[0]
        return np.clip(x, -hi, hi), polished is not None


def _active_set_box(H: np.ndarray, g: np.ndarray, hi: np.ndarray, iterations: int = 50
                    ) -> np.ndarray | None:
    """The minimiser of ½ fᵀHf + gᵀf on −hi ≤ f ≤ hi (H SPD, hi > 0) by the primal-dual
    active set method (Hintermüller, Ito and Kunisch, SIAM J. Optim. 2002), from every entry
    at the bound its unconstrained sign points to; None if its sets do not settle into a
    point meeting the optimality conditions within ``iterations``."""
    n = len(g)
    f = np.clip(-g, -hi, hi)
    u = -(H @ f + g)  # the joint velocity each f leaves: −∂/∂f
    scale = 1.0 / max(np.abs(np.diag(H)).max(), np.finfo(float).tiny)
    for _ in range(iterations):
        trial = f + scale * u
        upper, lower = trial > hi, trial < -hi
        free = ~(upper | lower)
        f_new = np.where(upper, hi, np.where(lower, -hi, 0.0))
        if free.any():
            rhs = -g[free] - H[np.ix_(free, ~free)] @ f_new[~free]
            f_new[free] = np.linalg.solve(H[np.ix_(free, free)], rhs)
        u_new = -(H @ f_new + g)
        u_new[free] = 0.0
        settled = np.array_equal(f_new, f) and np.array_equal(u_new, u)
        f, u = f_new, u_new
        if settled:
            break
    tol = 1e-12 * max(1.0, float(np.abs(hi).max()))
    ok = (np.all(np.abs(f) <= hi + tol) and np.all(u[upper] >= 0) and np.all(u[lower] <= 0))
    return f if ok and n else None
