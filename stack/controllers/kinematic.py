"""Kinematic (velocity-command) control: the report's E1–E4.

Joint space, e = q_d − q:
- ``kinematic-open``  q̇ = q̇_d                                  (E1)
- ``kinematic-p``     q̇ = q̇_d + Kp e                           (E2, Kp = λ)
- ``kinematic-pi``    q̇ = q̇_d + Kp e + Ki ∫e dt                (E3; the integral updated
                       before use, as the report's PID codes do)
Task space, e = x_d − x:
- ``resolved-rate``   q̇ = J⁺(ẋ_d + Kp e)                      (E4, Γ = Kp)
  J⁺ = Jᵀ(JJᵀ)⁻¹ damped along near-singular directions (see :mod:`stack.task_space`):
  exact away from singularities, bounded joint speeds at them.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.controllers.base import Controller
from stack.controllers.integral import WithIntegral
from stack.model.robot import Robot
from stack.reference import Reference
from stack.task_space import TaskSpace, damped_pinv


class KinematicOpenLoop(Controller):
    name = "kinematic-open"
    command = "velocity"
    needs = ("q", "v")

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        return ref.v.copy()


class KinematicP(Controller):
    name = "kinematic-p"
    command = "velocity"
    needs = ("q", "v")
    gain_names = ("kp",)
    gain_units = {"kp": "1/s"}

    def __init__(self, robot: Robot, kp=4.0):
        super().__init__(robot)
        self.set_gains(kp=kp)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        return ref.v + self._kp(pin.difference(self.model, q, ref.q))


class KinematicPI(WithIntegral, Controller):
    name = "kinematic-pi"
    command = "velocity"
    needs = ("q", "v")
    gain_names = ("kp", "ki")
    gain_units = {"kp": "1/s", "ki": "1/s²"}

    def __init__(self, robot: Robot, kp=4.0, ki=1.0):
        super().__init__(robot)
        self.set_gains(kp=kp, ki=ki)
        self._make_integral(robot.nv, None, None, 0.1)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        e = pin.difference(self.model, q, ref.q)
        self.integral.add(e, self.dt)
        return ref.v + self._kp(e) + self._ki(self.integral.value)


class ResolvedRate(Controller):
    name = "resolved-rate"
    command = "velocity"
    space = "task"
    needs = ("x", "dx")
    gain_names = ("kp",)
    gain_units = {"kp": "1/s"}

    def __init__(self, robot: Robot, task: TaskSpace, kp=4.0):
        super().__init__(robot)
        self.task = task
        self.set_gains(kp=kp)
        self._zero = np.zeros(robot.nv)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        st = self.task.evaluate(self.model, self.data, q, self._zero)
        return damped_pinv(st.J) @ (ref.dx + self._kp(self.task.error(ref.x, st.x)))
