"""Full parameters that are physically consistent and reproduce the identified base parameters.

Each body's ten parameters are written through Pinocchio's log-Cholesky parameters φ
(``pin.LogCholeskyParameters``: every φ ∈ R¹⁰ gives a positive mass and a positive definite
pseudo-inertia, so a valid inertia; Rucker and Wensing, "Smooth parameterization of rigid-body
inertia", RA-L 2022). Nonlinear least squares (scipy's ``least_squares``, trust region, with
Pinocchio's analytic ∂θ/∂φ) fits

    min ‖(β(θ(φ), b, c) − β̂) / s‖² + λ ‖φ − φ_nominal‖²,

s = σ_β + :data:`S_FLOOR` ‖β̂‖∞ (the estimate's standard deviations: a precise parameter
weighs more), λ = :data:`PRIOR`: the nominal model decides only what the data cannot (the
directions that do not change β). A noise-free fit reproduces β̂ to ~1e-9 relative. A
friction parameter that comes out negative is then set to 0 (not physical; the largest such
change is ``friction_clipped``): a bound in the fit instead stalled it near a true zero
friction, 3e-5 away from β̂.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin

from stack.identification.regressor import BODY, BaseParameters

__all__ = ["consistent_parameters"]

PRIOR = 1e-8
PASSES = 4
RESTART_BELOW = 1e-10  # base residual (relative) under which no pass is restarted
S_FLOOR = 1e-12


def _theta_of_phi(phi: np.ndarray, bodies: int) -> tuple[np.ndarray, np.ndarray]:
    """(θ of every body, block-diagonal ∂θ/∂φ) for stacked log-Cholesky parameters."""
    theta = np.empty(BODY * bodies)
    jac = np.zeros((BODY * bodies, BODY * bodies))
    for i in range(bodies):
        s = slice(BODY * i, BODY * (i + 1))
        lc = pin.LogCholeskyParameters(phi[s])
        theta[s] = lc.toDynamicParameters()
        jac[s, s] = lc.calculateJacobian()
    return theta, jac


def log_cholesky_of(inertia: pin.Inertia) -> np.ndarray:
    """φ with θ(φ) = the inertia's parameters (by least squares from φ = 0; inertias too near
    the boundary, such as a point mass, are approached as closely as the fit goes)."""
    from scipy.optimize import least_squares

    target = inertia.toDynamicParameters()

    def residual(phi):
        return pin.LogCholeskyParameters(phi).toDynamicParameters() - target

    def jacobian(phi):
        return pin.LogCholeskyParameters(phi).calculateJacobian()

    return least_squares(residual, np.zeros(BODY), jac=jacobian, xtol=1e-15, ftol=1e-15,
                         gtol=1e-15, max_nfev=2000).x


def consistent_parameters(model: pin.Model, base: BaseParameters, beta: np.ndarray,
                          sigma: np.ndarray, *, friction: bool = True) -> dict:
    """The full parameters θ̂ (inertias valid by construction), friction b̂, ĉ ≥ 0, and the fit's
    figures: {"theta", "b", "c", "inertias", "base_residual" (max |β(θ̂) − β̂| / ‖β̂‖∞),
    "success"}."""
    from scipy.optimize import least_squares

    bodies, nv = model.njoints - 1, model.nv
    phi0 = np.concatenate([log_cholesky_of(model.inertias[j]) for j in range(1, model.njoints)])
    n_phi = phi0.size
    n_fric = 2 * nv if friction else 0
    x0 = np.concatenate([phi0, np.zeros(n_fric)])
    scale = np.asarray(sigma, dtype=float) + S_FLOOR * max(np.abs(beta).max(), 1e-300)
    lam = np.sqrt(PRIOR)
    P = np.zeros((base.rank, n_phi + n_fric))  # β = P θ_full
    P[np.arange(base.rank), base.columns] = 1.0
    P[:, base.rest] += base.K

    def split(x):
        theta, jac = _theta_of_phi(x[:n_phi], bodies)
        return np.concatenate([theta, x[n_phi:]]), jac

    def residual(x):
        full, _ = split(x)
        return np.concatenate([(P @ full - beta) / scale, lam * (x[:n_phi] - phi0)])

    def jacobian(x):
        _, jac = split(x)
        J = np.zeros((base.rank + n_phi, n_phi + n_fric))
        J[:base.rank, :n_phi] = (P[:, :n_phi] @ jac) / scale[:, None]
        J[:base.rank, n_phi:] = P[:, n_phi:] / scale[:, None]
        J[base.rank:, :n_phi] = lam * np.eye(n_phi)
        return J

    # (a trial step may overflow exp in θ(φ): the trust region rejects it; no warning)
    # A pass that stalls (a trust region shrunk on an ill-conditioned body, e.g. a light link
    # carrying a heavy payload) is restarted from where it ended, up to PASSES times.
    x = x0
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for _ in range(PASSES):
            fit = least_squares(residual, x, jac=jacobian, method="trf", xtol=1e-15,
                                ftol=1e-15, gtol=1e-15, max_nfev=500, x_scale="jac")
            x = fit.x
            if np.abs(P @ split(x)[0] - beta).max() <= RESTART_BELOW * np.abs(beta).max():
                break
    full, _ = split(fit.x)
    clipped = np.minimum(full[BODY * bodies:], 0.0)  # a negative friction is not physical
    full[BODY * bodies:] -= clipped
    theta = full[: BODY * bodies]
    inertias = [pin.Inertia.FromDynamicParameters(theta[BODY * i:BODY * (i + 1)])
                for i in range(bodies)]
    b = full[BODY * bodies:BODY * bodies + nv] if friction else np.zeros(nv)
    c = full[BODY * bodies + nv:] if friction else np.zeros(nv)
    return {"theta": full, "b": b, "c": c, "inertias": inertias,
            "base_residual": float(np.abs(P @ full - beta).max() / np.abs(beta).max()),
            "friction_clipped": float(np.abs(clipped).max(initial=0.0)),
            "success": bool(fit.success)}
