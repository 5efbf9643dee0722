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
direction (f_i = dt c_i sign(u₀_i)), which holds on most steps of a moving arm; else ProxQP
(:class:`~stack.controllers.qp.DenseQP`) and the exact solution on its active set
(:func:`~stack.controllers.qp.polish_box`).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from stack.errors import StackError


class FrictionStep:
    """The implicit friction step of one plant (b, c per joint); keeps its QP warm."""

    def __init__(self, b: np.ndarray, c: np.ndarray):
        self.b, self.c = np.asarray(b, dtype=float), np.asarray(c, dtype=float)
        self._qp = None

    def __call__(self, M: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
        """v⁺ from v [rad/s] under the mass matrix M [kg·m²] over dt [s]."""
        A = M.copy()
        A.flat[:: len(v) + 1] += dt * self.b
        factor = cho_factor(A)
        u0 = cho_solve(factor, M @ v)
        limit = dt * self.c
        if not limit.any():
            return u0
        sliding = np.sign(u0)
        u = u0 - cho_solve(factor, limit * sliding)
        if np.all(sliding != 0) and np.array_equal(np.sign(u), sliding):
            return u
        f = self.impulse(cho_solve(factor, np.eye(len(v))), u0, limit)
        u = u0 - cho_solve(factor, f)
        # a joint whose impulse is inside its bound sticks: v⁺_i = 0 exactly (optimality), not
        # the rounding of u₀ − A⁻¹f
        u[np.abs(f) < limit * (1.0 - 1e-9)] = 0.0
        return u

    def impulse(self, A_inv: np.ndarray, u0: np.ndarray, limit: np.ndarray) -> np.ndarray:
        """f = argmin ½ fᵀ A⁻¹ f − u₀ᵀ f on |f| ≤ limit (the dual above)."""
        from stack.controllers.qp import DenseQP, polish_box

        n = len(u0)
        if self._qp is None:
            self._qp = DenseQP(n, 0, 0)
        H = 0.5 * (A_inv + A_inv.T)
        problem, status, _ = self._qp.solve(H, -u0, None, None, None, None, None, -limit, limit)
        if status != "PROXQP_SOLVED":
            raise StackError(f"the implicit friction step has no solution (ProxQP: {status})")
        polished = polish_box(H, -u0, -limit, limit, problem.x, problem.z)
        return np.clip(problem.x if polished is None else polished[0], -limit, limit)
