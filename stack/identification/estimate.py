"""Base parameters from sampled positions and torques: derivatives, weighted least squares, σ.

Derivatives. q and τ are filtered alike by a zero-phase Butterworth low-pass (scipy's
``filtfilt``, order :data:`FILTER_ORDER`, cut-off ``cutoff`` [Hz]; off when None) and q is
differentiated by the five-point central difference, v_k = (q_{k−2} − 8q_{k−1} + 8q_{k+1} −
q_{k+2}) / 12dt, and the same again for a (error O(dt⁴) on a smooth motion). The first and
last :data:`EDGE` seconds are dropped (the filter's and the stencil's edges), and so are the
samples within :data:`ZERO_WINDOW` samples (plus 1.5 / cut-off seconds when filtered) of a
joint velocity's sign change or with a joint
slower than :data:`V_MIN` (Coulomb friction switches there: the motion is not smooth, and the
column sign(v) is not known from noisy data). Filtered data are then decimated to one sample
every 1 / (:data:`DECIMATE` × cut-off) s, so that the samples least squares treats as
independent nearly are (Gautier's parallel filtering and decimation).

Estimate. Ordinary least squares first; then each joint's residual variance σ_j², and weighted
least squares with the weights 1/σ_j² (Gautier's WLS). The covariance of β̂ is
(Wᵀ Σ⁻¹ W)⁻¹, its standard deviations σ_β; relative σ = σ_β / |β̂|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stack.errors import InvalidArgument
from stack.identification.regressor import BaseParameters, regressor_rows

__all__ = ["Estimate", "derivatives", "estimate"]

FILTER_ORDER = 4
EDGE = 0.25  # [s]
ZERO_WINDOW = 5  # samples (the two stencils reach 4 samples)
DECIMATE = 2.5  # filtered data are kept every 1 / (2.5 cut-off) s
V_MIN = 0.05  # [rad/s]: a sample with a joint slower than this is dropped (Coulomb friction
# switches there: the motion is not smooth, and sign(v) is not known from noisy data)


def _five_point(x: np.ndarray, dt: float) -> np.ndarray:
    d = np.full_like(x, np.nan)
    d[2:-2] = (x[:-4] - 8 * x[1:-3] + 8 * x[3:-1] - x[4:]) / (12.0 * dt)
    return d


def derivatives(t, q, tau, dt: float, cutoff: float | None, *, reversals: bool = False):
    """(keep mask, q, v, a, τ) after filtering and differentiating (module docstring);
    ``reversals=True`` keeps the samples at a velocity's sign change or with a slow joint
    (a model without a Coulomb column, such as a learned residual, can use them)."""
    if cutoff is not None:
        from scipy.signal import butter, filtfilt

        nyquist = 0.5 / dt
        if not 0 < cutoff < nyquist:
            raise InvalidArgument(f"the filter's cut-off must lie in (0, {nyquist:g}) Hz, got "
                                  f"{cutoff}")
        b, a = butter(FILTER_ORDER, cutoff / nyquist)
        q = filtfilt(b, a, q, axis=0)
        tau = filtfilt(b, a, tau, axis=0)
    v = _five_point(q, dt)
    acc = _five_point(v, dt)
    keep = (t >= t[0] + EDGE) & (t <= t[-1] - EDGE) & np.all(np.isfinite(acc), axis=1)
    # a filter spreads each switch of the friction over about 1.5 / cut-off seconds
    window = ZERO_WINDOW + (0 if cutoff is None else int(np.ceil(1.5 / (cutoff * dt))))
    flips = np.zeros(len(t), dtype=bool)
    sign = np.sign(np.nan_to_num(v))
    change = np.any(sign[1:] != sign[:-1], axis=1)
    for k in np.flatnonzero(change):
        flips[max(0, k - window):k + window + 2] = True
    slow = np.any(np.abs(np.nan_to_num(v)) < V_MIN, axis=1)
    if not reversals:
        keep &= ~flips & ~slow
    if cutoff is not None:  # decimate: filtered samples closer than 1/(2.5 fc) are not
        # independent, and least squares' σ assumes they are
        step = max(1, int(1.0 / (DECIMATE * cutoff * dt)))
        keep &= (np.arange(len(t)) % step) == 0
    return keep, q, v, acc, tau


@dataclass
class Estimate:
    beta: np.ndarray  # base parameters
    sigma: np.ndarray  # their standard deviations
    joint_sigma: np.ndarray  # residual σ of each joint's torque [N·m]
    residual_rms: float  # [N·m]
    condition: float  # of the weighted base regressor (columns scaled to unit norm)
    samples: int


def estimate(model, base: BaseParameters, q, v, a, tau, *, friction: bool = True) -> Estimate:
    """β̂, σ and fit figures from (N, nv) samples (module docstring)."""
    nv = model.nv
    W = regressor_rows(model, q, v, a, friction=friction)[:, base.columns]
    y = np.asarray(tau, dtype=float).reshape(-1)
    if W.shape[0] <= W.shape[1]:
        raise InvalidArgument(f"{W.shape[0] // nv} samples cannot fix {W.shape[1]} base "
                              "parameters: record longer")
    beta, *_ = np.linalg.lstsq(W, y, rcond=None)
    res = (y - W @ beta).reshape(-1, nv)
    dof = max(1, res.shape[0] - W.shape[1] // nv)
    joint_sigma = np.sqrt(np.sum(res**2, axis=0) / dof)
    floor = 1e-12 * max(1.0, float(np.abs(y).max()))
    w = 1.0 / np.maximum(joint_sigma, floor)
    weights = np.tile(w, len(res))
    Ww, yw = W * weights[:, None], y * weights
    beta, *_ = np.linalg.lstsq(Ww, yw, rcond=None)
    res_w = yw - Ww @ beta
    # (Wᵀ Σ⁻¹ W)⁻¹ with Σ re-estimated from the weighted residuals
    scale = float(res_w @ res_w) / max(1, len(yw) - len(beta))
    cov = np.linalg.pinv(Ww.T @ Ww) * scale
    residual = (y - W @ beta)
    norms = np.linalg.norm(Ww, axis=0)
    sv = np.linalg.svd(Ww / np.maximum(norms, 1e-300), compute_uv=False)
    return Estimate(beta, np.sqrt(np.maximum(np.diag(cov), 0.0)), joint_sigma,
                    float(np.sqrt(np.mean(residual**2))), float(sv[0] / sv[-1]),
                    res.shape[0])
