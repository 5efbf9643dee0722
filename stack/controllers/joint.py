"""Joint-space torque controllers (the report's E5, E6, E7).

With e = q_d − q and ė = v_d − v:

- ``feed-forward``      τ = M(q_d) a_d + n(q_d, v_d) = rnea(q_d, v_d, a_d)           (E5)
- ``computed-torque``   τ = rnea(q, v, a_d + Kd ė + Kp e)                             (E6)
- ``pd-gravity``        τ = Kp e + Kd ė + g(q)
- ``pid-gravity``       τ = Kp e + Ki ∫e dt + Kd ė + g(q)                              (E7)
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack._checks import as_gain
from stack.controllers.base import Controller, ErrorIntegral, Reference
from stack.robot import Robot


class FeedForward(Controller):
    """Open-loop inverse dynamics of the reference: τ = rnea(q_d, v_d, a_d)."""

    name = "feed-forward"

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        return pin.rnea(self.model, self.data, ref.q, ref.v, ref.a)


class ComputedTorque(Controller):
    """τ = rnea(q, v, a_d + Kd ė + Kp e): with a perfect model, ë + Kd ė + Kp e = 0."""

    name = "computed-torque"
    gain_names = ("kp", "kd")

    def __init__(self, robot: Robot, kp=4.0, kd=4.0):
        super().__init__(robot)
        self.kp = as_gain("kp", kp, robot.nv)
        self.kd = as_gain("kd", kd, robot.nv)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        model = self.model
        a = ref.a + self._kd(ref.v - v) + self._kp(pin.difference(model, q, ref.q))
        return pin.rnea(model, self.data, q, v, a)


class PDGravity(Controller):
    """τ = Kp e + Kd ė + g(q)."""

    name = "pd-gravity"
    gain_names = ("kp", "kd")

    def __init__(self, robot: Robot, kp=4.0, kd=4.0):
        super().__init__(robot)
        self.kp = as_gain("kp", kp, robot.nv)
        self.kd = as_gain("kd", kd, robot.nv)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        e = pin.difference(self.model, q, ref.q)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        return self._kp(e) + self._kd(ref.v - v) + g


class PIDGravity(Controller):
    """τ = Kp e + Ki ∫e dt + Kd ė + g(q), the integral updated as in the report.

    ``anti_windup`` is ``None`` (default), ``"clamp"`` or ``"back-calculation"`` against
    ``torque_limit`` [N·m] (default: the URDF's effort limits, none where absent); see
    :class:`~stack.controllers.base.ErrorIntegral`.
    """

    name = "pid-gravity"
    gain_names = ("kp", "ki", "kd")

    def __init__(
        self,
        robot: Robot,
        kp=4.0,
        ki=4.0,
        kd=4.0,
        anti_windup=None,
        torque_limit=None,
        tracking_time=0.1,
    ):
        super().__init__(robot)
        nv = robot.nv
        self.kp = as_gain("kp", kp, nv)
        self.ki = as_gain("ki", ki, nv)
        self.kd = as_gain("kd", kd, nv)
        if anti_windup not in (None, "none") and torque_limit is None:
            torque_limit = robot.torque_limit
        self.integral = ErrorIntegral(nv, anti_windup, torque_limit, nv, tracking_time)

    def reset(self, dt: float) -> None:
        super().reset(dt)
        self.integral.reset()

    @property
    def state(self):
        return {"integral": self.integral.value.copy()}

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        e = pin.difference(self.model, q, ref.q)
        integral = self.integral
        integral.add(e, self.dt)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        tau = self._kp(e) + self._kd(ref.v - v) + self._ki(integral.value) + g
        if integral.wound_up(tau):
            limit = integral.limit
            if integral.mode == "clamp":
                pushing = (np.abs(tau) > limit) & (np.sign(e) == np.sign(tau))
                undo = np.where(pushing, e * self.dt, 0.0)
                integral.value -= undo
                tau = tau - self.ki @ undo
            else:
                excess = np.clip(tau, -limit, limit) - tau
                integral.value += np.linalg.solve(self.ki, excess) * (
                    self.dt / integral.tracking_time
                )
        return tau
