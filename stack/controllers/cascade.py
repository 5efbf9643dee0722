"""Cascade / backstepping control in task space (the report's E8, eqs. 18–23).

Derivation
----------
States x1 = μ (task position, m) and x2 = q̇ (joint velocity, nv), with

    ẋ1 = J(q) x2,        M(q) ẋ2 + n(q, x2) = τ.

Step 1. Position error e1 = x1 − μ_d, V1 = ½ e1ᵀe1, ė1 = J x2 − μ̇_d. Choose the virtual
velocity α = J⁺ w with w = μ̇_d − k1 e1 (J⁺ = Jᵀ(JJᵀ)⁻¹, so Jα = w); if x2 were α,
V̇1 = −k1|e1|².

Step 2. Velocity error e2 = x2 − α. Then ė1 = J(e2 + α) − μ̇_d = −k1 e1 + J e2, and with
V = ½(e1ᵀe1 + e2ᵀe2):

    V̇ = −k1|e1|² + e1ᵀJ e2 + e2ᵀ(M⁻¹(τ − n) − α̇).

Choosing
    τ = n + M(α̇ − Jᵀe1 − k2 e2)
cancels the cross term (e1ᵀJe2 − e2ᵀJᵀe1 = 0) and leaves

    V̇ = −k1|e1|² − k2|e2|² ≤ 0,

so e1, e2 → 0 exponentially for k1, k2 > 0 with a perfect model and J of full row rank.

α̇ is exact: α̇ = J⁺ẇ + J̇⁺w, ẇ = μ̈_d − k1(J x2 − μ̇_d), and for a full-row-rank J
J̇⁺ = −J⁺J̇J⁺ + (I − J⁺J) J̇ᵀ (JJᵀ)⁻¹ (reducing to −J⁻¹J̇J⁻¹ for a square J); J̇ is
Pinocchio's frame Jacobian time variation. (JJᵀ)⁻¹ is damped near singularities as
elsewhere, where the guarantee above becomes approximate but torques stay bounded.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.controllers.base import Controller
from stack.model._pin import mass_matrix
from stack.model.robot import Robot
from stack.reference import Reference
from stack.task_space import TaskSpace, damped_inverse_spd


class Backstepping(Controller):
    """E8: τ = n + M(α̇ − Jᵀe1 − k2 e2) with α = J⁺(μ̇_d − k1 e1); k1 [1/s], k2 [1/s]."""

    name = "backstepping"
    space = "task"
    needs = ("x", "dx", "ddx")
    gain_names = ("k1", "k2")
    gain_units = {"k1": "1/s", "k2": "1/s"}

    def __init__(self, robot: Robot, task: TaskSpace, k1=4.0, k2=4.0):
        super().__init__(robot)
        self.task = task
        self.set_gains(k1=k1, k2=k2)
        self._last_lyapunov = np.nan

    def gain_size(self, name: str) -> int:
        """k1 acts on the task error (m axes), k2 on the joint-velocity error (nv)."""
        return self.robot.nv if name == "k2" else self.task.m

    @property
    def last_lyapunov(self) -> float:
        """V = ½(e1ᵀe1 + e2ᵀe2) at the last step (kept by the kernel when one runs)."""
        return self._last_lyapunov if self.kernel is None else self.kernel.last_lyapunov

    @last_lyapunov.setter
    def last_lyapunov(self, value: float) -> None:
        self._last_lyapunov = float(value)
        if self.kernel is not None:
            self.kernel.last_lyapunov = float(value)

    def errors(self, q, v, ref: Reference):
        """The cascade's errors e1, e2 at (q, v) and what they are made of.

        Returns (e1, e2, w, task state, J⁺, (JJᵀ)⁻¹, J̇), with α = J⁺w.
        """
        model, data, task = self.model, self.data, self.task
        st = task.evaluate(model, data, q, v)
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        dJ = task.jacobian_time_variation(model, data)
        J = st.J
        JJt_inv = damped_inverse_spd(J @ J.T)
        J_pinv = J.T @ JJt_inv
        e1 = -task.error(ref.x, st.x)
        w = ref.dx - self._k1(e1)
        alpha = J_pinv @ w
        return e1, v - alpha, w, st, J_pinv, JJt_inv, dJ

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        e1, e2, w, st, J_pinv, JJt_inv, dJ = self.errors(q, v, ref)
        J = st.J
        w_dot = ref.ddx - self._k1(st.dx - ref.dx)
        N = np.eye(self.robot.nv) - J_pinv @ J
        dJ_pinv = -J_pinv @ dJ @ J_pinv + N @ dJ.T @ JJt_inv
        alpha_dot = J_pinv @ w_dot + dJ_pinv @ w
        M = mass_matrix(self.model, self.data, q)
        n = pin.nonLinearEffects(self.model, self.data, q, v)
        self._last_lyapunov = 0.5 * (e1 @ e1 + e2 @ e2)
        return n + M @ (alpha_dot - J.T @ e1 - self._k2(e2))

    def lyapunov(self, q, v, ref: Reference) -> float:
        """V = ½(e1ᵀe1 + e2ᵀe2) at (q, v)."""
        e1, e2, *_ = self.errors(q, v, ref)
        return 0.5 * float(e1 @ e1 + e2 @ e2)
