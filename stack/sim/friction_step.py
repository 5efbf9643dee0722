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
primal-dual active set method (a few linear solves; it can cycle on a general SPD Hessian,
about 0.1 % of calls on physical mass matrices), and where its sets repeat, a primal active set
method, which terminates for any strictly convex QP. Both end on the optimality conditions,
checked; the step is exact (no iterative tolerance). ProxQP is not used here: on a light link
the dual's Hessian A⁻¹ spans 1e3 and more, and a solve it reported as converged left a sliding
joint's impulse 1 % inside its bound.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve


class FrictionStep:
    """The implicit friction step of one plant (b, c per joint)."""

    def __init__(self, b: np.ndarray, c: np.ndarray):
        self.b, self.c = np.asarray(b, dtype=float), np.asarray(c, dtype=float)
        self._coulomb = np.flatnonzero(self.c > 0)  # the joints with a Coulomb term

    def __call__(self, M: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
        """v⁺ from v [rad/s] under the mass matrix M [kg·m²] over dt [s]. A state that is not
        finite (or whose momentum M v is not) is returned as it is: the simulator reports the
        divergence."""
        Mv = M @ v
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(Mv))):
            return v
        A = M.copy()
        A.flat[:: len(v) + 1] += dt * self.b
        factor = cho_factor(A)
        u0 = cho_solve(factor, Mv)
        limit = dt * self.c
        S = self._coulomb
        if not len(S):
            return u0
        sliding = np.sign(u0)
        u = u0 - cho_solve(factor, limit * sliding)
        if np.all(sliding[S] != 0) and np.array_equal(np.sign(u[S]), sliding[S]):
            return u
        A_inv = cho_solve(factor, np.eye(len(v)))
        f = np.zeros(len(v))
        H = A_inv[np.ix_(S, S)]
        f[S] = box_qp(0.5 * (H + H.T), -u0[S], limit[S])
        u = u0 - cho_solve(factor, f)
        # a joint whose impulse is inside its bound sticks: v⁺_i = 0 exactly (optimality)
        u[S[np.abs(f[S]) < limit[S]]] = 0.0
        return u


def box_qp(H: np.ndarray, g: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The minimiser of ½ fᵀHf + gᵀf on −hi ≤ f ≤ hi (H symmetric positive definite,
    hi > 0): the primal-dual active set method, then where it cycles the primal one."""
    f = _primal_dual(H, g, hi)
    if f is None:
        f = _primal(H, g, hi)
    return f


def _optimal(H, g, hi, f) -> bool:
    """The optimality conditions: inside the box; the velocity u = −(Hf + g) zero where f is
    inside, of f's sign where f is at a bound (to rounding)."""
    u = -(H @ f + g)
    tol_f = 1e-12 * hi
    tol_u = 1e-10 * max(float(np.abs(g).max()), float(np.abs(H).max() * hi.max()), 1e-300)
    upper, lower = f >= hi - tol_f, f <= -hi + tol_f
    inside = ~(upper | lower)
    return bool(np.all(np.abs(f) <= hi + tol_f) and np.all(u[upper & ~lower] >= -tol_u)
                and np.all(u[lower & ~upper] <= tol_u) and np.all(np.abs(u[inside]) <= tol_u))


def _solve_free(H, g, hi, side) -> np.ndarray:
    """f with the entries of ``side`` +1 / −1 at their upper / lower bound and the rest (0)
    minimising the cost."""
    f = np.where(side > 0, hi, np.where(side < 0, -hi, 0.0))
    free = side == 0
    if free.any():
        rhs = -g[free] - H[np.ix_(free, ~free)] @ f[~free]
        f[free] = np.linalg.solve(H[np.ix_(free, free)], rhs)
    return f


def _primal_dual(H, g, hi, iterations: int = 30) -> np.ndarray | None:
    """Hintermüller, Ito and Kunisch's primal-dual active set method (SIAM J. Optim. 2002),
    from every entry at the bound its unconstrained sign points to; None when its sets
    repeat without meeting the optimality conditions."""
    side = np.sign(-g).astype(int)
    scale = 1.0 / max(float(np.abs(np.diag(H)).max()), np.finfo(float).tiny)
    seen = set()
    for _ in range(iterations):
        key = side.tobytes()
        if key in seen:
            return None
        seen.add(key)
        f = _solve_free(H, g, hi, side)
        if _optimal(H, g, hi, f):
            return f
        u = -(H @ f + g)
        u[side == 0] = 0.0
        trial = f + scale * u
        side = np.where(trial > hi, 1, np.where(trial < -hi, -1, 0))
    return None


def _primal(H, g, hi) -> np.ndarray:
    """The primal active set method for a strictly convex box QP (Nocedal and Wright,
    Numerical Optimization, §16.5), from f = 0 (feasible): each iteration moves to the working
    set's minimiser or to the first bound on the way (then fixed there), or releases the fixed
    entry whose velocity has the most wrong sign. It terminates (the cost falls strictly at
    every release); the iteration cap only guards against rounding."""
    n = len(g)
    f, side = np.zeros(n), np.zeros(n, dtype=int)
    for _ in range(50 * n + 50):
        target = _solve_free(H, g, hi, side)
        step = target - f
        alpha, block = 1.0, -1
        for i in np.flatnonzero(side == 0):
            if step[i] > 0 and target[i] > hi[i]:
                a = (hi[i] - f[i]) / step[i]
            elif step[i] < 0 and target[i] < -hi[i]:
                a = (-hi[i] - f[i]) / step[i]
            else:
                continue
            if a < alpha:
                alpha, block = a, i
        f = f + alpha * step
        if block >= 0:
            side[block] = 1 if step[block] > 0 else -1
            f[block] = hi[block] * side[block]
            continue
        u = -(H @ f + g)
        wrong = np.where(side > 0, -u, np.where(side < 0, u, 0.0))
        worst = int(np.argmax(wrong))
        if wrong[worst] <= 1e-12 * max(float(np.abs(u).max()), 1e-300):
            return f
        side[worst] = 0
    raise FloatingPointError("the implicit friction step's active set did not settle")
