"""Adaptive computed torque (Slotine–Li): the model's inertial parameters estimated online.

With e = q_d − q, ė = v_d − v, the reference velocity and acceleration v_r = v_d + Λ e,
a_r = a_d + Λ ė and the sliding variable s = ė + Λ e = v_r − v:

    τ = Y(q, v, v_r, a_r) θ̂ + K_D s,        θ̂̇ = Γ Yᵀ s

where θ holds every body's ten dynamic parameters (m, m·c, the inertia about the joint frame:
Pinocchio's ``Inertia.toDynamicParameters`` order) and Y θ = M(q) a_r + C(q, v) v_r + g(q).
Pinocchio's regressor Y_p(q, v, a) (``computeJointTorqueRegressor``: Y_p θ = rnea(q, v, a))
gives Y by polarisation, as the Christoffel C(q, v) v_r is the symmetric bilinear form
B(v, v_r) of c(q, v) = C(q, v) v = B(v, v):

    Y(q, v, v_r, a_r) = Y_p(q, 0, a_r) + ¼ [Y_p(q, v + v_r, 0) − Y_p(q, v − v_r, 0)]
                      = 2 Y_p(q, (v + v_r)/(2√2), a_r) − Y_p(q, (v − v_r)/2, a_r)

(the second form, two calls instead of three, is the one computed; Pinocchio's
``computeCoriolisMatrix`` is that C, to 1e-15, and Ṁ − 2C is skew-symmetric as the stability
proof needs). With the Lyapunov function
V = ½ sᵀ M s + ½ θ̃ᵀ Γ⁻¹ θ̃, V̇ = −sᵀ K_D s ≤ 0 in continuous time; the update here is explicit
Euler over the control period, with θ̂ used, then updated.

Projection: after each update every body's mass is kept ≥ 0 (a negative mass is the first
thing an unprojected estimate reaches on a light link); the inertias themselves are not
projected onto the physically consistent set.

Λ [1/s] is ``--kp`` (default 10), K_D [N·m·s/rad] is ``--kd`` (default 20 1/s × each joint's
diagonal of M(q_home)); Γ (one scalar, the adaptation gain on every parameter) is the
constructor's ``gamma`` (default 1). The initial estimate is the controller's (nominal) model.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack._pin import mass_matrix
from stack.controllers.base import Controller
from stack.identification.regressor import model_parameters
from stack.reference import Reference
from stack.robot import Robot

GAMMA = 1.0  # adaptation gain Γ (× identity) [parameter units² per (N·m·rad/s·s)]
# the default K_D: 20 1/s times each joint's diagonal of M at home [N·m·s/rad] (a K_D in
# torque units that suits a shoulder makes a light wrist unstable at dt = 10 ms)
KD_PER_INERTIA = 20.0
_SQRT8_INV = 1.0 / np.sqrt(8.0)


def parameters_of(model: pin.Model) -> np.ndarray:
    """θ: every body's ten dynamic parameters, in joint order (the identification's order,
    :func:`stack.identification.regressor.model_parameters`)."""
    return model_parameters(model)


class AdaptiveComputedTorque(Controller):
    """Slotine–Li adaptive computed torque (see the module docstring)."""

    name = "adaptive-computed-torque"
    gain_names = ("lam", "kd")
    gain_units = {"lam": "1/s", "kd": "N·m·s/rad"}
    diagnostics_name = "adaptation"  # summary.json's key for diagnostics_summary()

    def __init__(self, robot: Robot, lam=10.0, kd=None, gamma=GAMMA):
        super().__init__(robot)
        if kd is None:  # scaled by each joint's inertia: a light wrist gets a light K_D
            kd = KD_PER_INERTIA * np.diag(mass_matrix(robot.model, self.data, robot.home))
        self.set_gains(lam=lam, kd=kd)
        self.gamma = float(gamma)
        if not (self.gamma > 0 and np.isfinite(self.gamma)):
            from stack.errors import InvalidArgument

            raise InvalidArgument(f"gamma must be a positive number, got {gamma}")
        self.theta_nominal = parameters_of(robot.model)
        self.theta = self.theta_nominal.copy()
        self._masses = np.arange(0, len(self.theta), 10)  # the mass entry of every body
        self._history: list[np.ndarray] = []
        self.true_parameters: np.ndarray | None = None  # the plant's, where a run knows them

    def reset(self, dt: float) -> None:
        super().reset(dt)
        self.theta = self.theta_nominal.copy()
        self._history = []

    def regressor(self, q, v, v_r, a_r) -> np.ndarray:
        """Y(q, v, v_r, a_r): Y θ = M(q) a_r + C(q, v) v_r + g(q), from two regressor calls:
        Y = 2 Y_p(q, (v + v_r)/(2√2), a_r) − Y_p(q, (v − v_r)/2, a_r). With c(x) = B(x, x)
        the bilinear Coriolis form, 2 c((v + v_r)/(2√2)) − c((v − v_r)/2) = B(v, v_r), and
        the acceleration and gravity parts add up to one each (2 − 1)."""
        model, data = self.model, self.data
        Y = 2.0 * pin.computeJointTorqueRegressor(model, data, q, (v + v_r) * _SQRT8_INV, a_r)
        return Y - pin.computeJointTorqueRegressor(model, data, q, 0.5 * (v - v_r), a_r)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        e = pin.difference(self.model, q, ref.q)
        de = ref.v - v
        v_r = ref.v + self._lam(e)
        a_r = ref.a + self._lam(de)
        s = de + self._lam(e)
        Y = self.regressor(q, v, v_r, a_r)
        tau = Y @ self.theta + self._kd(s)
        theta = self.theta + (self.gamma * self.dt) * (Y.T @ s)
        masses = theta[self._masses]
        theta[self._masses] = np.maximum(masses, 0.0)
        self.theta = theta
        self._history.append(theta)
        return tau

    @property
    def state(self) -> dict[str, np.ndarray]:
        return {"theta": self.theta.copy()}

    def diagnostics(self) -> dict[str, np.ndarray]:
        """θ̂ after each control step (one row per step), as ``theta_hat`` in log.npz."""
        p = len(self.theta)
        return {"theta_hat": np.array(self._history).reshape(-1, p)}

    def diagnostics_summary(self) -> dict:
        out = {"theta_final": self.theta.tolist(), "theta_nominal": self.theta_nominal.tolist()}
        if self.true_parameters is not None:
            true = self.true_parameters
            scale = max(float(np.linalg.norm(true)), 1e-12)
            out["theta_true"] = true.tolist()
            out["relative_error_final"] = float(np.linalg.norm(self.theta - true) / scale)
            out["relative_error_nominal"] = float(
                np.linalg.norm(self.theta_nominal - true) / scale)
        return out
