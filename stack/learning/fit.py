"""Fit the residual: one scikit-learn Gaussian process per joint on a sparse inducing set.

Inputs are standardized (each of q, v, a to zero mean and unit standard deviation over the
training samples). The inducing set is chosen by greedy farthest-point (k-centre) sampling on
the standardized inputs (Gonzalez 1985): start from the training sample nearest their mean,
then repeatedly add the sample farthest from those already chosen, up to ``inducing`` (M)
samples: every training sample then lies within the last added distance of one of them, so
the set covers the visited region evenly, its dense and its sparse parts alike, and the
choice is deterministic. Each joint's GP (``GaussianProcessRegressor``, ``normalize_y``) is
fitted on those M samples with the kernel

    ConstantKernel(c) · RBF(ℓ ∈ R^{3 nv}, anisotropic) + WhiteKernel(σ²_n),

its hyperparameters by maximizing the log marginal likelihood (L-BFGS-B, scikit-learn's,
``restarts`` more starts drawn from the bounds with seed ``seed``). The joints share the
inducing inputs (so a prediction forms their differences once) and nothing else. The
training samples that are not inducing ones serve only the standardization.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from stack.errors import InvalidArgument
from stack.learning.data import Samples, input_names
from stack.learning.residual import ResidualModel

__all__ = ["Fit", "farthest_points", "fit_residual"]

INDUCING = 100  # default M
MIN_TRAINING = 20  # fewer training samples are refused
# hyperparameter bounds (inputs standardized, the target normalized to unit variance)
LENGTH_BOUNDS = (1e-2, 1e3)
SIGNAL_BOUNDS = (1e-3, 1e3)
NOISE_BOUNDS = (1e-6, 1.0)  # σ_n ≥ 1e-3 of the target's σ: K stays well conditioned
JITTER = 1e-10  # scikit-learn's alpha: added to K's diagonal (σ²_n is learned beside it)


class Fit:
    """What :func:`fit_residual` returns: the model, the fitted regressors (scikit-learn's,
    kept in memory only, for the tests' cross-check) and the report."""

    def __init__(self, model: ResidualModel, regressors: list, report: dict, heldout: dict):
        self.model, self.regressors, self.report, self.heldout = model, regressors, report, \
            heldout


def farthest_points(Xs: np.ndarray, m: int) -> np.ndarray:
    """Indices of ``m`` rows of ``Xs`` by greedy farthest-point sampling (module docstring)."""
    n = len(Xs)
    if m >= n:
        return np.arange(n)
    chosen = np.empty(m, dtype=int)
    chosen[0] = int(np.argmin(np.sum(Xs**2, axis=1)))  # (standardized: nearest the mean)
    dist = np.sum((Xs - Xs[chosen[0]]) ** 2, axis=1)
    for i in range(1, m):
        chosen[i] = int(np.argmax(dist))
        np.minimum(dist, np.sum((Xs - Xs[chosen[i]]) ** 2, axis=1), out=dist)
    return chosen


def _kernel(d: int):
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    return (ConstantKernel(1.0, SIGNAL_BOUNDS) * RBF(np.full(d, np.sqrt(d)), LENGTH_BOUNDS)
            + WhiteKernel(1e-2, NOISE_BOUNDS))


def _at_bounds(kernel) -> list[str]:
    """The hyperparameters a fit left on a bound (a length scale at its upper bound: the
    residual does not depend on that input)."""
    out, i = [], 0
    for hp in kernel.hyperparameters:
        if hp.fixed:
            continue
        for k in range(hp.n_elements):
            lo, hi = kernel.bounds[i]
            if min(abs(kernel.theta[i] - lo), abs(kernel.theta[i] - hi)) < 1e-3:
                out.append(f"{hp.name}[{k}]" if hp.n_elements > 1 else hp.name)
            i += 1
    return out


def fit_residual(samples: Samples, meta: dict, *, inducing: int = INDUCING, restarts: int = 0,
                 seed: int = 0) -> Fit:
    """Fit the residual of ``samples`` (module docstring); ``meta`` (the arm, its model's
    parameters ``model_theta``, the logs) goes into the model's record."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from threadpoolctl import threadpool_limits

    if isinstance(inducing, bool) or int(inducing) != inducing or inducing < 2:
        raise InvalidArgument(f"--inducing takes a whole number ≥ 2, got {inducing!r}")
    if isinstance(restarts, bool) or int(restarts) != restarts or restarts < 0:
        raise InvalidArgument(f"--restarts takes a whole number ≥ 0, got {restarts!r}")
    train, held = ~samples.held_out, samples.held_out
    if train.sum() < MIN_TRAINING or not held.any():
        raise InvalidArgument(
            f"the logs give {int(train.sum())} training and {int(held.sum())} held-out "
            f"samples; learning needs {MIN_TRAINING} and 1 at least: record longer (every "
            "4th block of 2 s is held out)")
    X, r = samples.X[train], samples.r[train]
    nv = r.shape[1]
    x_mean = X.mean(axis=0)
    x_scale = X.std(axis=0)
    x_scale[x_scale < 1e-12] = 1.0  # (an input that never changed: left unscaled)
    Xs = (X - x_mean) / x_scale
    start = time.perf_counter()
    chosen = farthest_points(Xs, int(inducing))
    Z = Xs[chosen]
    rows = []
    # (BLAS on one thread: on matrices of a few hundred rows, threads only contend)
    with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # (bounds reached: reported)
        for j in range(nv):
            gp = GaussianProcessRegressor(_kernel(X.shape[1]), alpha=JITTER, normalize_y=True,
                                          n_restarts_optimizer=int(restarts),
                                          random_state=seed)
            gp.fit(Z, r[chosen, j])
            rows.append(gp)
    elapsed = time.perf_counter() - start
    model = ResidualModel(
        x_mean=x_mean, x_scale=x_scale, inducing=Z,
        length_scale=np.array([gp.kernel_.k1.k2.length_scale for gp in rows]),
        signal_var=np.array([gp.kernel_.k1.k1.constant_value for gp in rows]),
        noise_var=np.array([gp.kernel_.k2.noise_level for gp in rows]),
        alpha=np.stack([gp.alpha_ for gp in rows], axis=1),
        cholesky=np.stack([gp.L_ for gp in rows]),
        y_mean=np.array([float(np.atleast_1d(gp._y_train_mean)[0]) for gp in rows]),
        y_scale=np.array([float(np.atleast_1d(gp._y_train_std)[0]) for gp in rows]),
        model_theta=np.asarray(meta["model_theta"], dtype=float),
        meta={k: v for k, v in meta.items() if k != "model_theta"})
    # held-out figures
    Xh, rh = samples.X[held], samples.r[held]
    mean, std = model.predict(Xh)
    err = rh - mean
    within = np.abs(err) <= 2.0 * std
    names = input_names(nv)
    report = {
        "samples": {"training": int(train.sum()), "held_out": int(held.sum()),
                    "inducing": int(len(chosen))},
        "inducing_rule": "greedy farthest-point (k-centre) sampling on the standardized "
                         "inputs, from the sample nearest their mean",
        "kernel": "ConstantKernel * RBF(anisotropic) + WhiteKernel, on the normalized "
                  "target; hyperparameters by the log marginal likelihood",
        "restarts": int(restarts), "training_time_s": elapsed,
        "joints": [{
            "kernel": str(gp.kernel_),
            "length_scale": dict(zip(names, np.asarray(gp.kernel_.k1.k2.length_scale,
                                                       dtype=float).tolist())),
            "log_marginal_likelihood": float(gp.log_marginal_likelihood_value_),
            "at_bounds": _at_bounds(gp.kernel_),
        } for gp in rows],
        "heldout_rms": {
            "before": np.sqrt(np.mean(rh**2, axis=0)).tolist(),
            "after": np.sqrt(np.mean(err**2, axis=0)).tolist(),
            "before_all": float(np.sqrt(np.mean(rh**2))),
            "after_all": float(np.sqrt(np.mean(err**2))),
            "unit": "N·m"},
        "calibration": {"within_2_sigma": within.mean(axis=0).tolist(),
                        "within_2_sigma_all": float(within.mean()),
                        "sigma_mean": std.mean(axis=0).tolist()},
    }
    model.meta["fit"] = report
    heldout = {"t": samples.t[held], "log": samples.log[held], "measured": rh,
               "predicted": mean, "sigma": std}
    return Fit(model, rows, report, heldout)
