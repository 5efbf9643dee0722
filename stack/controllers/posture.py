"""The null-space posture of the task-space laws on redundant arms."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.controllers.base import linear_map
from stack.errors import InvalidArgument

#: what the posture pulls towards: ``"home"`` (q* = q_home, v* = 0, a fixed posture) or
#: ``"reference"`` (q* = q_ref(t), v* = v_ref(t): the reference's own joints, the IK solution
#: inside the joint limits that :mod:`stack.reference` sampled)
POSTURE_TARGETS = ("home", "reference")


class NullSpacePosture:
    """Posture torque τ0 = M (Kp (q* − q) + Kd (v* − v)), projected by Nᵀ = I − Jᵀ J̄ᵀ.

    J̄ = M⁻¹ Jᵀ Λ is the dynamically consistent generalised inverse, so the projected torque
    produces no task-space acceleration: it shapes only the self-motion of a redundant arm.
    τ0 is an acceleration scaled by M, so Kp [1/s²] and Kd [1/s] mean the same on every arm
    (a light wrist and a heavy shoulder settle alike, and explicit integrators stay stable).

    The target (q*, v*) is ``(q_home, 0)`` or, with ``target="reference"``, the reference's
    joints ``(ref.q, ref.v)`` at each step. Why the difference matters: the self-motion comes
    to rest where the M-weighted error vanishes, (I − J̄ J)(q* − q) = 0, not where q is nearest
    q*. M weighs a light distal joint by its small inertia, so a fixed q* barely holds it: on a
    planar 3-link arm whose j3 inertia is 1/45 of j1's, the posture towards q = 0 let j3 wind
    to 4.32 rad (past its ±3.1 rad limit) while j1, j2 stayed near q*. With q* = q_ref(t) the
    target lies on the self-motion manifold at every step, so its rest point is q = q_ref(t)
    whatever the metric: the arm keeps the reference's joints, inside the limits.
    """

    def __init__(self, q_home: np.ndarray, kp: np.ndarray, kd: np.ndarray, model: pin.Model,
                 target: str = "home"):
        if target not in POSTURE_TARGETS:
            raise InvalidArgument(f"unknown posture target {target!r}; valid targets: "
                                  f"{', '.join(POSTURE_TARGETS)}")
        self.q_home, self.kp, self.kd, self.model = q_home, kp, kd, model
        self.target = target
        self._kp, self._kd = linear_map(kp), linear_map(kd)

    def torque(self, q, v, J, Jbar_T, M, ref=None) -> np.ndarray:
        """The projected posture torque [N·m]; ``ref`` (a Reference) for the reference target."""
        if self.target == "reference":
            a0 = self._kp(pin.difference(self.model, q, ref.q)) + self._kd(ref.v - v)
        else:
            a0 = self._kp(pin.difference(self.model, q, self.q_home)) - self._kd(v)
        tau0 = M @ a0
        return tau0 - J.T @ (Jbar_T @ tau0)
