"""Physical consistency of estimated inertial parameters, kept by a projection the adaptive
law's Lyapunov argument allows.

A body's ten parameters θ_i (Pinocchio's ``Inertia.toDynamicParameters`` order) are
physically consistent when its pseudo-inertia P(θ_i) = [[½ tr(I) 𝟙 − I, m c], [(m c)ᵀ, m]]
(``pin.PseudoInertia``, linear in θ_i) is positive semidefinite: some mass distribution has
them, so m ≥ 0, the inertia about the centre of mass is positive semidefinite and meets the
triangle inequalities. The set C of such θ is a convex cone.

After each update the adaptive law maps its estimate x onto C with a projection in the
metric G = Γ'⁻¹: any such projection onto a convex set that contains the true θ moves x no
farther from it in that metric, so ½ θ̃ᵀ Γ'⁻¹ θ̃ does not rise and the Lyapunov argument
stands (tested). The projection is computed by outer approximation: C lies inside each
half-space uᵀ P(θ_i) u ≥ 0; every round adds, for each body still inconsistent, the
half-space of its most negative eigenvector, and projects x in the metric G onto the
intersection of all the half-spaces so far (a nonnegative least-squares problem in their
multipliers, :func:`nnls`). Each round's point is itself such a projection onto a
superset of C, so the guarantee holds at every round; rounds stop when every body's smallest
eigenvalue is at least −``TOL`` × its ‖P‖_F, or after ``ROUNDS`` (counted).

The metric. Γ' = Γ + g N Nᵀ, with N an orthonormal basis of the directions of θ no motion can
reveal (the null space of every regressor: the parameters beside the base parameters, from
:func:`stack.identification.regressor.base_parameters`) and g = ``NULL_GAIN`` × Γ's largest
eigenvalue. The law is the same with Γ' as with Γ, since Nᵀ Yᵀ = 0 (its update Γ Yᵀ s is
Γ' Yᵀ s), and the Lyapunov function is ½ sᵀ M s + ½ θ̃ᵀ Γ'⁻¹ θ̃. What g changes is where
the projection moves the estimate: mostly along N, which no torque depends on, and as little
as it can along the identifiable directions the law is adapting. With Γ's own metric
instead, under the excitation-shaped Γ, the projection held the 2-DOF arm's base parameters
at 7 % off after 60 s of adaptive-pe (0.15 % with this metric, as without a projection).

The boundary layer. The projection acts when a body leaves C_δ = {λ_min(P) ≥ −δ ‖P‖_F}
(δ = ``layer``, default ``LAYER``), and its rounds then stop once every body is within
δ/10 of C (``STOP_SHARE``; within ``TOL`` where δ is TOL or less). Every round is still a
projection onto a superset of C, so the Lyapunov argument is the same for every δ (as for
the projection operators of adaptive control, whose estimates live in a layer around the
set the true parameters are in). What δ changes is how often it acts and how long: where
the estimate rides the boundary of C (UR5 under the E6 mismatch), it is otherwise
projected back onto it on nearly every step (96 % of the steps at δ = TOL, 1.4 % at
δ = 1e-3), and the rounds from δ down to TOL are the most (the cuts converge linearly).
Between projections the estimate is consistent to δ: its smallest pseudo-inertia eigenvalue
is at least −δ ‖P‖_F (for the report's link 1, 2 kg with ‖P‖_F = 2.5, a second moment of
−2.5e-3 kg·m² along one direction, against its 0.5 kg·m² along the link).

Cost: a Cholesky factor per body on every step; when the projection acts, a few eigensolves
and small NNLS per round, 2–10 rounds (``python scripts/bench.py --only adaptive_along``).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

# a body is consistent when λ_min(P) ≥ −TOL ‖P‖_F: Γ' spans 1e3·cond(Γ) and more, and at
# 1e-10 some projections under a dense Γ stalled at 6e-9 on a point-mass link (the rounding
# of x + Γ' Aᵀ μ along N), round after round
TOL = 1e-8
ROUNDS = 50  # outer-approximation rounds at most per step
LAYER = 1e-3  # δ: the estimate is projected when a body's λ_min(P) < −δ ‖P‖_F
STOP_SHARE = 0.1  # ... and its rounds stop once every body's λ_min(P) ≥ −δ/10 ‖P‖_F (or TOL)
NULL_GAIN = 1e3  # g / λ_max(Γ) on the unidentifiable directions

# P(θ_i) = Σ_k θ_ik E_k: the pseudo-inertia of each unit parameter vector (Pinocchio's map)
BASIS = np.array([pin.PseudoInertia.FromDynamicParameters(e).toMatrix() for e in np.eye(10)])


def pseudo_inertias(theta: np.ndarray) -> np.ndarray:
    """Every body's 4×4 pseudo-inertia, (n_bodies, 4, 4)."""
    return np.einsum("bk,kij->bij", theta.reshape(-1, 10), BASIS)


def _spectra(theta: np.ndarray):
    """Every body's pseudo-inertia eigenvalues (ascending), eigenvectors and ‖P‖_F."""
    P = pseudo_inertias(theta)
    w, V = np.linalg.eigh(P)
    return w, V, np.linalg.norm(P, axis=(1, 2))


def inconsistency(theta: np.ndarray) -> np.ndarray:
    """Per body, −λ_min(P) / ‖P‖_F (≤ TOL: consistent; 0 for an all-zero body)."""
    w, _, norm = _spectra(theta)
    return np.where(norm > 0, -w[:, 0] / np.where(norm > 0, norm, 1.0), 0.0)


def unidentifiable_directions(model: pin.Model) -> np.ndarray:
    """An orthonormal basis (p, p − rank) of the θ no joint torque depends on."""
    from stack.identification.regressor import base_parameters

    base = base_parameters(model, friction=False)
    Z = np.zeros((10 * (model.njoints - 1), len(base.rest)))
    Z[base.rest, np.arange(len(base.rest))] = 1.0
    Z[base.columns] = -base.K
    return np.linalg.qr(Z)[0] if Z.shape[1] else Z


def nnls(Q: np.ndarray, b: np.ndarray, tol: np.ndarray, max_iter: int) -> np.ndarray:
    """μ ≥ 0 minimising ½ μᵀ Q μ + bᵀ μ (Q positive semidefinite): Lawson and Hanson's
    active-set method for nonnegative least squares (Solving Least Squares Problems, 1974,
    ch. 23; the algorithm of ``scipy.optimize.nnls``) on its normal equations. A column enters
    while its gradient w = −(Q μ + b) exceeds ``tol`` (one per column). Here Q = A Γ' Aᵀ and
    b = A x for the cuts A, so w_j is minus cut j's value at θ(μ), at its own body's scale."""
    k = len(b)
    mu, passive = np.zeros(k), np.zeros(k, dtype=bool)

    def solve_passive():
        s = np.zeros(k)
        s[passive] = np.linalg.lstsq(Q[np.ix_(passive, passive)], -b[passive], rcond=None)[0]
        return s

    s = mu
    for _ in range(max_iter):
        w = -(Q @ mu + b)
        ratio = np.where(~passive & (w > tol), w / tol, -np.inf)
        if not np.isfinite(ratio.max()):
            break
        passive[int(np.argmax(ratio))] = True
        for _ in range(3 * k + 3):
            s = solve_passive()
            low = passive & (s <= 0)
            if not low.any():
                break
            steps = np.where(low, mu / np.where(low, mu - s, 1.0), np.inf)
            leaving = int(np.argmin(steps))
            mu = mu + steps[leaving] * (s - mu)
            zero = 1e-14 * np.abs(mu).max()
            out = passive & (mu <= zero)
            out[leaving] = True
            passive &= ~out
            mu[out] = 0.0
        mu = np.where(passive, s, 0.0)
    return mu


class ConsistentProjection:
    """The projection onto C in the metric Γ'⁻¹ (module docstring), for one law's Γ."""

    def __init__(self, model: pin.Model, layer: float = LAYER):
        self.p = 10 * (model.njoints - 1)
        self.layer = max(layer, TOL)  # δ (module docstring)
        self.stop = max(TOL, STOP_SHARE * layer)  # where the rounds stop (module docstring)
        self.N = unidentifiable_directions(model)
        self.set_gamma(1.0)

    def set_gamma(self, gamma) -> None:
        """Γ (a positive number or an SPD matrix): the metric's Γ'."""
        G = gamma * np.eye(self.p) if np.ndim(gamma) == 0 else np.asarray(gamma, dtype=float)
        g = NULL_GAIN * np.linalg.eigvalsh(G)[-1]
        self.gamma_metric = G + g * (self.N @ self.N.T)  # Γ'
        self.reset()

    def reset(self) -> None:
        self.active_steps = 0  # steps the estimate left C and was projected
        self.rounds_max = 0
        self.capped = 0  # steps that ended after ROUNDS rounds, still (slightly) outside

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """x itself when in C_δ, else its projection onto C (module docstring)."""
        if self.layer > self.stop and not len(self._violations(x, self.layer)[0]):
            return x
        bad, U = self._violations(x, self.stop)
        if not len(bad):
            return x
        # min ½ ‖θ − x‖²_{Γ'⁻¹} s.t. a_jᵀ θ ≥ 0: θ = x + Γ' Aᵀ μ with μ ≥ 0 minimising
        # ½ μᵀ (A Γ' Aᵀ) μ + (A x)ᵀ μ
        G = self.gamma_metric
        cuts: list[tuple[int, np.ndarray]] = []  # (body, a): aᵀ θ_body ≥ 0
        theta, rounds = x, 0
        while len(bad) and rounds < ROUNDS:
            cuts += [(int(body), np.einsum("kij,i,j->k", BASIS, u, u)) for body, u in zip(bad, U)]
            A = np.zeros((len(cuts), self.p))
            for j, (body, a) in enumerate(cuts):
                A[j, 10 * body:10 * body + 10] = a
            GAt = G @ A.T
            b = A @ x
            tol = np.array([1e-13 * np.abs(a).sum() * np.abs(x[10 * body:10 * body + 10]).max()
                            for body, a in cuts])
            mu = nnls(A @ GAt, b, tol, 50 * len(cuts))
            theta = x + GAt @ mu
            rounds += 1
            bad, U = self._violations(theta, self.stop)
        self.active_steps += 1
        self.rounds_max = max(self.rounds_max, rounds)
        self.capped += bool(len(bad))
        return theta

    @staticmethod
    def _violations(theta, tol=TOL):
        """The bodies with λ_min(P) < −tol ‖P‖_F and, per body, its most negative
        eigenvector."""
        w, V, norm = _spectra(theta)
        bad = np.flatnonzero(w[:, 0] < -tol * norm)
        return bad, V[bad, :, 0]

    def record(self) -> dict:
        return {"layer": self.layer, "active_steps": self.active_steps,
                "rounds_max": self.rounds_max, "capped_steps": self.capped}
