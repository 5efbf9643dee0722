"""A learned residual r̂(x) with its σ̂, predicted with NumPy from the arrays a fit saved.

The model of each joint j is a Gaussian process fitted by scikit-learn
(:mod:`stack.learning.fit`) on M inducing inputs Z (standardized, shared by the joints) with
the kernel c_j · exp(−½ Σ_d (x_d − z_d)² / ℓ_jd²) + σ²_n,j δ(x, z). What prediction needs is
kept as plain arrays (``residual.npz``, never a pickle):

- ``x_mean``, ``x_scale`` (d,): the standardization x_s = (x − x_mean) / x_scale of the input
  x = (q [rad], v [rad/s], a [rad/s²]);
- ``inducing`` (M, d): Z, standardized;
- ``length_scale`` (nv, d), ``signal_var`` (nv,), ``noise_var`` (nv,): ℓ, c, σ²_n of each
  joint's fitted kernel (on the normalized target);
- ``alpha`` (M, nv): scikit-learn's ``alpha_`` = (K + jitter I)⁻¹ y_n of each joint;
- ``cholesky`` (nv, M, M): its ``L_``, the lower Cholesky factor of K + jitter I;
- ``y_mean``, ``y_scale`` (nv,): the target's normalization y_n = (r − y_mean) / y_scale [N·m];
- ``model_theta`` (10·nb,): the inertial parameters of the model the residual is relative to;
- ``meta``: JSON (the arm, its joints, gravity, the logs, the fit's report).

Prediction (scikit-learn's ``GaussianProcessRegressor.predict`` written out): with
k_j = c_j exp(−½ ((Z − x_s)² @ ℓ_j⁻²)), r̂_j = y_scale_j (k_jᵀ α_j) + y_mean_j [N·m] and
σ̂_j² = y_scale_j² (c_j + σ²_n,j − ‖L_j⁻¹ k_j‖²): the σ of a new measured residual (noise
included), the one the calibration is checked against. L⁻¹ is formed once when the file is
loaded. r̂ alone (:meth:`ResidualModel.mean_one`, what a control step needs) costs one (M, d)
difference, one (M, d) × (d, nv) product and a weighted sum; σ̂ adds nv matrix-vector
products of size M (:meth:`ResidualModel.predict_one`, or many inputs at once by
:meth:`ResidualModel.predict`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stack.errors import InvalidArgument

__all__ = ["FILE", "ResidualModel", "load_residual"]

FILE = "residual.npz"
ARRAYS = ("x_mean", "x_scale", "inducing", "length_scale", "signal_var", "noise_var", "alpha",
          "cholesky", "y_mean", "y_scale", "model_theta")
FORMAT = "stack-learned-residual-1"


@dataclass
class ResidualModel:
    """The arrays above (module docstring) and ``meta`` (a dict)."""

    x_mean: np.ndarray
    x_scale: np.ndarray
    inducing: np.ndarray
    length_scale: np.ndarray
    signal_var: np.ndarray
    noise_var: np.ndarray
    alpha: np.ndarray
    cholesky: np.ndarray
    y_mean: np.ndarray
    y_scale: np.ndarray
    model_theta: np.ndarray
    meta: dict

    def __post_init__(self):
        nv, d = self.length_scale.shape
        m = self.inducing.shape[0]
        self.nv, self.dim, self.size = nv, d, m
        # what a step reads, formed once: −½/ℓ² as a (d, nv) matrix, the weights
        # y_scale c α (M, nv), L⁻¹ (nv, M, M) and the prior variances c + σ²_n
        self._g = (-0.5 / self.length_scale**2).T.copy()
        self._b = self.alpha * (self.y_scale * self.signal_var)
        eye = np.eye(m)
        self._l_inv = np.stack([_lower_inverse(self.cholesky[j], eye) for j in range(nv)])
        self._prior = self.signal_var + self.noise_var
        self._inv_scale = 1.0 / self.x_scale

    # ---------------------------------------------------------------- prediction
    def mean_one(self, x: np.ndarray) -> np.ndarray:
        """r̂ [N·m] at one input x = (q, v, a) of size 3 nv: what a control step needs."""
        diff = self.inducing - (x - self.x_mean) * self._inv_scale
        # (M, nv) exponentials of the kernel, weighted and summed over the inducing inputs
        return (np.exp(np.dot(diff * diff, self._g)) * self._b).sum(axis=0) + self.y_mean

    def predict_one(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r̂ [N·m], σ̂ [N·m]) at one input x (module docstring)."""
        diff = self.inducing - (x - self.x_mean) * self._inv_scale
        e = np.exp(np.dot(diff * diff, self._g))
        k = e * self.signal_var  # (M, nv)
        w = np.matmul(self._l_inv, k.T[:, :, None])[:, :, 0]  # (nv, M)
        var = self._prior - np.einsum("jm,jm->j", w, w)
        return ((e * self._b).sum(axis=0) + self.y_mean,
                np.sqrt(np.maximum(var, 0.0)) * self.y_scale)

    def predict(self, X: np.ndarray, chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
        """(r̂, σ̂), each (N, nv) [N·m], at N inputs X (N, 3 nv), ``chunk`` rows at a time."""
        from scipy.spatial.distance import cdist

        X = np.atleast_2d(X)
        mean, std = np.empty((len(X), self.nv)), np.empty((len(X), self.nv))
        for lo in range(0, len(X), chunk):
            rows = slice(lo, lo + chunk)
            Xs = (X[rows] - self.x_mean) / self.x_scale
            for j in range(self.nv):
                ell = self.length_scale[j]
                sq = cdist(Xs / ell, self.inducing / ell, "sqeuclidean")
                K = self.signal_var[j] * np.exp(-0.5 * sq)  # (n, M)
                mean[rows, j] = K @ self.alpha[:, j]
                W = self._l_inv[j] @ K.T
                std[rows, j] = np.sqrt(np.maximum(self._prior[j] - np.sum(W * W, axis=0),
                                                  0.0))
        return mean * self.y_scale + self.y_mean, std * self.y_scale

    # ---------------------------------------------------------------- the arm
    def check_arm(self, robot, where: str) -> None:
        """InvalidArgument unless this residual was learned for ``robot``'s model: the same
        arm (name, joints), gravity and inertial parameters."""
        meta = self.meta
        joints = list(robot.joint_names)
        if meta.get("joints") != joints:
            raise InvalidArgument(
                f"{where} was learned for arm {meta.get('robot')!r} (joints "
                f"{', '.join(map(str, meta.get('joints') or []))}), not for {robot.name!r} "
                f"(joints {', '.join(joints)}): learn one from runs of this arm")
        gravity = float(np.linalg.norm(robot.model.gravity.linear))
        if abs(gravity - float(meta.get("gravity", gravity))) > 1e-9:
            raise InvalidArgument(
                f"{where} was learned with gravity {meta['gravity']:g} m/s², this run has "
                f"{gravity:g}: learn from runs with the same --gravity")
        from stack.identification.regressor import model_parameters

        theta = model_parameters(robot.model)
        scale = max(float(np.abs(theta).max()), 1e-12)
        gap = float(np.abs(theta - self.model_theta).max()) / scale if \
            theta.shape == self.model_theta.shape else np.inf
        if gap > 1e-9:
            raise InvalidArgument(
                f"{where} is the residual of another model of {robot.name!r} (its inertial "
                f"parameters differ by {gap:.3g} of the largest): learn one from runs of "
                "this model (the same URDF)")

    # ---------------------------------------------------------------- files
    def save(self, path: Path) -> Path:
        from stack.output.atomic import atomic_path

        arrays = {k: getattr(self, k) for k in ARRAYS}
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, format=FORMAT, meta=json.dumps(self.meta), **arrays)
        return path


def _lower_inverse(L: np.ndarray, eye: np.ndarray) -> np.ndarray:
    from scipy.linalg import solve_triangular

    return solve_triangular(L, eye, lower=True, check_finite=False)


def load_residual(folder, flag: str = "--residual") -> ResidualModel:
    """The :class:`ResidualModel` in ``folder``/residual.npz (or the file itself), checked:
    InvalidArgument naming the folder and what is wrong."""
    folder = Path(folder)
    path = folder / FILE if folder.is_dir() else folder
    where = f"{flag} {str(folder)!r}"
    if not path.is_file():
        raise InvalidArgument(f"{where}: no {FILE} there (give the --out folder of "
                              "scripts/learn.py)")
    try:
        with np.load(path, allow_pickle=False) as data:
            if "format" not in data.files or str(data["format"]) != FORMAT:
                raise InvalidArgument(f"{where}: {path.name} is not a learned residual "
                                      f"(written by scripts/learn.py)")
            missing = [k for k in (*ARRAYS, "meta") if k not in data.files]
            if missing:
                raise InvalidArgument(f"{where}: {path.name} has no {', '.join(missing)}")
            arrays = {k: np.asarray(data[k], dtype=float) for k in ARRAYS}
            meta = json.loads(str(data["meta"]))
    except InvalidArgument:
        raise
    except Exception as exc:  # (cut short, not a zip, pickled or foreign data)
        detail = " ".join(str(exc).split())[:200]
        raise InvalidArgument(f"{where}: cannot read {path.name} ({type(exc).__name__}: "
                              f"{detail})") from None
    nv, d = arrays["length_scale"].shape if arrays["length_scale"].ndim == 2 else (0, 0)
    m = arrays["inducing"].shape[0] if arrays["inducing"].ndim == 2 else 0
    shapes = {"x_mean": (d,), "x_scale": (d,), "inducing": (m, d), "signal_var": (nv,),
              "noise_var": (nv,), "alpha": (m, nv), "cholesky": (nv, m, m), "y_mean": (nv,),
              "y_scale": (nv,)}
    bad = [k for k, shape in shapes.items() if arrays[k].shape != shape]
    if nv == 0 or m == 0 or d != 3 * nv or bad or not isinstance(meta, dict):
        raise InvalidArgument(f"{where}: {path.name}'s arrays do not fit together "
                              f"({', '.join(bad) or 'sizes'}): write it again with learn.py")
    if not all(np.all(np.isfinite(a)) for a in arrays.values()):
        raise InvalidArgument(f"{where}: {path.name} holds values that are not finite")
    return ResidualModel(**arrays, meta=meta)
