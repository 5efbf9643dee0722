"""The null-space posture of the task-space laws on redundant arms."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.controllers.base import linear_map


class NullSpacePosture:
    """Posture torque τ0 = M (Kp (q_home − q) − Kd v), projected by Nᵀ = I − Jᵀ J̄ᵀ.

    J̄ = M⁻¹ Jᵀ Λ is the dynamically consistent generalised inverse, so the projected torque
    produces no task-space acceleration: it shapes only the self-motion of a redundant arm.
    τ0 is an acceleration scaled by M, so Kp [1/s²] and Kd [1/s] mean the same on every arm
    (a light wrist and a heavy shoulder settle alike, and explicit integrators stay stable).
    """

    def __init__(self, q_home: np.ndarray, kp: np.ndarray, kd: np.ndarray, model: pin.Model):
        self.q_home, self.kp, self.kd, self.model = q_home, kp, kd, model
        self._kp, self._kd = linear_map(kp), linear_map(kd)

    def torque(self, q, v, J, Jbar_T, M) -> np.ndarray:
        e = pin.difference(self.model, q, self.q_home)
        tau0 = M @ (self._kp(e) - self._kd(v))
        return tau0 - J.T @ (Jbar_T @ tau0)
