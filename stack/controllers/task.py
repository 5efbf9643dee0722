"""Task-space torque controllers (the report's E9–E12), for any task of dimension m ≤ nv.

With e = x_d − x, ė = ẋ_d − J v, Λ = (J M⁻¹ Jᵀ)⁻¹ (damped near singularities, see
:mod:`stack.task_space`) and J̄ᵀ = Λ J M⁻¹:

- ``task-feed-forward``  at the desired joint state (q_d, v_d) of the IK-mapped reference:
                         τ = J_dᵀ Λ_d (ẍ_d − J̇_d v_d) + n(q_d, v_d)                  (E9)
- ``operational-space``  τ = Jᵀ Λ (ẍ_d + Kd ė + Kp e − J̇ v) + n                       (E10)
                         (n in full: Jᵀ J̄ᵀ n is only its task-space share, the rest
                         Nᵀ n would drive a redundant arm's self-motion)
                         (for a square J: τ = M J⁻¹(ẍ_d + Kd ė + Kp e − J̇ v) + n, the
                         report's eqs. 16–17; with a perfect model ë + Kd ė + Kp e = 0)
- ``task-pd-gravity``    τ = Jᵀ (Kp e + Kd ė) + g(q)                                    (E11)
- ``task-pid-gravity``   τ = Jᵀ (Kp e + Ki ∫e dt + Kd ė) + g(q)                         (E12)

Redundant arms (m < nv) add a posture torque projected by Nᵀ = I − Jᵀ J̄ᵀ (dynamically
consistent: no task-space acceleration), pulling towards ``q_home`` or, with
``posture_target="reference"``, the reference's joints (q_ref, v_ref) (see
:class:`~stack.controllers.posture.NullSpacePosture` for why a user's arm needs the latter),
with gains ``kp_posture``, ``kd_posture`` [1/s², 1/s] (an acceleration, scaled by M); E9,
evaluated on the reference, has none. Near a singular configuration Λ and J⁺ are damped, so
torques stay bounded; the task error then grows along the lost direction instead of the
torque.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack._checks import as_gain
from stack.controllers.base import Controller
from stack.controllers.integral import WithIntegral
from stack.controllers.posture import NullSpacePosture
from stack.model._pin import mass_matrix
from stack.model.robot import Robot
from stack.reference import Reference
from stack.task_space import TaskSpace, damped_inverse_spd


class TaskController(Controller):
    """Shared set-up: the task space and, on a redundant arm, the null-space posture."""

    space = "task"
    needs = ("x", "dx", "ddx")
    takes_posture = True

    def __init__(self, robot: Robot, task: TaskSpace, kp_posture=10.0, kd_posture=None,
                 posture_target: str = "home"):
        super().__init__(robot)
        self.task = task
        self.posture = None
        if task.m < robot.nv:
            kp_n = as_gain("kp_posture", kp_posture, robot.nv)
            kd_n = as_gain(
                "kd_posture",
                2 * np.sqrt(np.diag(kp_n)) if kd_posture is None else kd_posture,
                robot.nv,
            )
            self.posture = NullSpacePosture(robot.home.copy(), kp_n, kd_n, robot.model,
                                            posture_target)

    def _inertia(self, q, J):
        """Λ and M⁻¹Jᵀ at q (M⁻¹ from Pinocchio's ABA-based computeMinverse)."""
        Minv_Jt = pin.computeMinverse(self.model, self.data, q) @ J.T
        return damped_inverse_spd(J @ Minv_Jt), Minv_Jt

    def _posture(self, q, v, J, ref, Lambda=None, Minv_Jt=None):
        """The projected posture torque (0 on a non-redundant arm)."""
        if self.posture is None:
            return 0.0
        if Lambda is None:
            Lambda, Minv_Jt = self._inertia(q, J)
        M = mass_matrix(self.model, self.data, q)
        return self.posture.torque(q, v, J, (Minv_Jt @ Lambda).T, M, ref)


class TaskFeedForward(TaskController):
    """E9: the task-space inverse dynamics of the reference, evaluated on the reference."""

    name = "task-feed-forward"
    needs = ("q", "v", "x", "dx", "ddx")
    takes_posture = False  # evaluated on the reference: no self-motion of its own to shape

    def __init__(self, robot: Robot, task: TaskSpace, **posture):
        super().__init__(robot, task, **posture)
        self.posture = None

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        st = self.task.evaluate(self.model, self.data, ref.q, ref.v)
        Lambda, _ = self._inertia(ref.q, st.J)
        n = pin.nonLinearEffects(self.model, self.data, ref.q, ref.v)
        # n in full (= Jᵀ J̄ᵀ n + Nᵀ n): on a redundant arm Jᵀ J̄ᵀ n alone leaves the
        # null-space share of gravity and Coriolis uncompensated
        return st.J.T @ (Lambda @ (ref.ddx - st.dJ_v)) + n


class OperationalSpace(TaskController):
    """E10: task-space computed torque (operational-space control)."""

    name = "operational-space"
    gain_names = ("kp", "kd")
    gain_units = {"kp": "1/s²", "kd": "1/s"}

    def __init__(self, robot: Robot, task: TaskSpace, kp=4.0, kd=4.0, **posture):
        super().__init__(robot, task, **posture)
        self.set_gains(kp=kp, kd=kd)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        st = self.task.evaluate(self.model, self.data, q, v)
        Lambda, Minv_Jt = self._inertia(q, st.J)
        n = pin.nonLinearEffects(self.model, self.data, q, v)
        a_x = ref.ddx + self._kd(ref.dx - st.dx) + self._kp(self.task.error(ref.x, st.x)) - st.dJ_v
        # n in full (see TaskFeedForward), so the posture alone acts in the null space
        tau = st.J.T @ (Lambda @ a_x) + n
        if self.posture is None:
            return tau
        return tau + self._posture(q, v, st.J, ref, Lambda, Minv_Jt)


class TaskPDGravity(TaskController):
    """E11: τ = Jᵀ(Kp e + Kd ė) + g(q)."""

    name = "task-pd-gravity"
    needs = ("x", "dx")
    gain_names = ("kp", "kd")
    gain_units = {"kp": "N/m", "kd": "N·s/m"}

    def __init__(self, robot: Robot, task: TaskSpace, kp=4.0, kd=4.0, **posture):
        super().__init__(robot, task, **posture)
        self.set_gains(kp=kp, kd=kd)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        st = self.task.evaluate(self.model, self.data, q, v)
        F = self._kp(self.task.error(ref.x, st.x)) + self._kd(ref.dx - st.dx)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        return st.J.T @ F + g + self._posture(q, v, st.J, ref)


class TaskPIDGravity(WithIntegral, TaskController):
    """E12: τ = Jᵀ(Kp e + Ki ∫e dt + Kd ė) + g(q), the integral in task space [m·s]."""

    name = "task-pid-gravity"
    needs = ("x", "dx")
    gain_names = ("kp", "ki", "kd")
    gain_units = {"kp": "N/m", "ki": "N/(m·s)", "kd": "N·s/m"}

    def __init__(
        self,
        robot: Robot,
        task: TaskSpace,
        kp=16.0,
        ki=0.5,
        kd=8.0,
        anti_windup=None,
        torque_limit=None,
        tracking_time=0.1,
        **posture,
    ):
        super().__init__(robot, task, **posture)
        self.set_gains(kp=kp, ki=ki, kd=kd)
        self._make_integral(task.m, anti_windup, torque_limit, tracking_time)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        st = self.task.evaluate(self.model, self.data, q, v)
        e = self.task.error(ref.x, st.x)
        integral = self.integral
        integral.add(e, self.dt)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        J = st.J
        F = self._kp(e) + self._kd(ref.dx - st.dx) + self._ki(integral.value)
        tau = J.T @ F + g
        if integral.wound_up(tau):
            tau = integral.unwind(tau, e, self.ki, self.dt, J)
        return tau + self._posture(q, v, J, ref)
