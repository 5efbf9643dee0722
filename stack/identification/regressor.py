"""The identification model τ = W(q, v, a) θ: Pinocchio's joint-torque regressor plus per-joint
friction columns, its base parameters, and the parameters of a model.

Parameters θ, in this order: for each moving joint j = 1..njoints−1, Pinocchio's ten dynamic
parameters of the body it carries (``Inertia.toDynamicParameters``: m [kg], m c [kg·m] (x, y,
z), I about the joint frame's origin [kg·m²] (xx, xy, yy, xz, yz, zz)), then, with friction,
the viscous b_i [N·m·s/rad] and the Coulomb c_i [N·m] of each joint (columns v_i and
sign(v_i)). Rows: the nv joint torques of each sample, stacked sample after sample.

Base parameters: the columns of W that random states excite independently, chosen by QR with
column pivoting of a regressor stacked over :data:`RANK_SAMPLES` random states (a column is
kept while |R_kk| > :data:`RANK_TOL` × |R_00|); every other column is a combination of those,
β = θ_base + K θ_rest with K = R_11⁻¹ R_12 (Gautier, "Numerical calculation of the base
inertial parameters of robots", 1991).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

__all__ = ["BaseParameters", "base_parameters", "model_parameters", "regressor_rows"]

RANK_TOL = 1e-8  # relative to the largest pivot
RANK_SAMPLES = 200
BODY = 10  # dynamic parameters of a body


def regressor_rows(model: pin.Model, q, v, a, *, friction: bool = True) -> np.ndarray:
    """W stacked over samples: (N·nv, 10·(njoints−1) [+ 2·nv]) for (N, nq) q and (N, nv)
    v, a."""
    q, v, a = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, v, a))
    n, nv = q.shape[0], model.nv
    cols = BODY * (model.njoints - 1)
    W = np.zeros((n * nv, cols + (2 * nv if friction else 0)))
    data = model.createData()
    for k in range(n):
        rows = slice(k * nv, (k + 1) * nv)
        W[rows, :cols] = pin.computeJointTorqueRegressor(model, data, q[k], v[k], a[k])
        if friction:
            W[rows, cols:cols + nv] = np.diag(v[k])
            W[rows, cols + nv:] = np.diag(np.sign(v[k]))
    return W


def model_parameters(model: pin.Model, b=None, c=None) -> np.ndarray:
    """θ of a model (and its friction b, c [per joint], when given)."""
    theta = np.concatenate([model.inertias[j].toDynamicParameters()
                            for j in range(1, model.njoints)])
    if b is None:
        return theta
    return np.concatenate([theta, np.asarray(b, dtype=float), np.asarray(c, dtype=float)])


@dataclass(frozen=True)
class BaseParameters:
    """The base parameters' structure: β = θ[columns] + K θ[rest]."""

    columns: np.ndarray  # indices of θ kept as base parameters (pivot order)
    rest: np.ndarray  # the other indices
    K: np.ndarray  # (r, len(rest))
    names: tuple  # a name per base parameter, e.g. "shoulder_pan_joint.m"

    @property
    def rank(self) -> int:
        return len(self.columns)

    def of(self, theta: np.ndarray) -> np.ndarray:
        """β of a full parameter vector θ."""
        return theta[self.columns] + self.K @ theta[self.rest]


PARAMETER_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


def parameter_names(model: pin.Model, friction: bool = True) -> list[str]:
    names = [f"{model.names[j]}.{p}" for j in range(1, model.njoints) for p in PARAMETER_NAMES]
    if friction:
        joints = [model.names[j] for j in range(1, model.njoints)]
        names += [f"{j}.viscous" for j in joints] + [f"{j}.coulomb" for j in joints]
    return names


def base_parameters(model: pin.Model, *, friction: bool = True, seed: int = 0
                    ) -> BaseParameters:
    """The base parameters of ``model`` (see the module docstring)."""
    from scipy.linalg import qr

    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -np.pi)
    hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, np.pi)
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    shape = (RANK_SAMPLES, model.nv)
    if model.nq == model.nv:
        q = rng.uniform(lo, hi, shape)
    else:  # continuous joints (cos, sin pairs): configurations on the manifold
        q = np.array([pin.integrate(model, pin.neutral(model), rng.uniform(-np.pi, np.pi,
                                                                           model.nv))
                      for _ in range(RANK_SAMPLES)])
    v, a = rng.normal(0, 1, shape), rng.normal(0, 1, shape)
    W = regressor_rows(model, q, v, a, friction=friction)
    _, R, perm = qr(W, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    r = int(np.count_nonzero(d > RANK_TOL * d[0]))
    K = np.linalg.solve(R[:r, :r], R[:r, r:])
    names = parameter_names(model, friction)
    K[np.abs(K) < 1e-10] = 0.0
    return BaseParameters(perm[:r], perm[r:], K, tuple(names[i] for i in perm[:r]))
