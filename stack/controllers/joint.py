"""Joint-space torque controllers (the report's E5, E6, E7).

With e = q_d − q and ė = v_d − v:

- ``feed-forward``      τ = M(q_d) a_d + n(q_d, v_d) = rnea(q_d, v_d, a_d)           (E5)
- ``computed-torque``   τ = rnea(q, v, a_d + Kd ė + Kp e)                             (E6)
- ``pd-gravity``        τ = Kp e + Kd ė + g(q)
- ``pid-gravity``       τ = Kp e + Ki ∫e dt + Kd ė + g(q)                              (E7)

Each also has a batched form, ``compute_batch``: the same arithmetic in the same order on B
rollouts at once (:mod:`stack.batch`: states and per-rollout gains are (nv, B) arrays, the
reference an (nv, 1) column, RNEA over a model pool; g(q) = rnea(q, 0, 0)).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.controllers.base import Controller
from stack.controllers.integral import WithIntegral
from stack.model.robot import Robot
from stack.reference import Reference


class FeedForward(Controller):
    """Open-loop inverse dynamics of the reference: τ = rnea(q_d, v_d, a_d)."""

    name = "feed-forward"

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        return pin.rnea(self.model, self.data, ref.q, ref.v, ref.a)

    @staticmethod
    def compute_batch(b, q, v, q_d, v_d, a_d) -> np.ndarray:
        shape = q.shape  # every rollout gets the same open-loop torque
        return b.rnea(*(np.broadcast_to(r, shape).copy() for r in (q_d, v_d, a_d)))


class ComputedTorque(Controller):
    """τ = rnea(q, v, a_d + Kd ė + Kp e): with a perfect model, ë + Kd ė + Kp e = 0."""

    name = "computed-torque"
    gain_names = ("kp", "kd")
    gain_units = {"kp": "1/s²", "kd": "1/s"}

    def __init__(self, robot: Robot, kp=4.0, kd=4.0):
        super().__init__(robot)
        self.set_gains(kp=kp, kd=kd)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        model = self.model
        a = ref.a + self._kd(ref.v - v) + self._kp(pin.difference(model, q, ref.q))
        return pin.rnea(model, self.data, q, v, a)

    @staticmethod
    def compute_batch(b, q, v, q_d, v_d, a_d) -> np.ndarray:
        return b.rnea(q, v, a_d + b.kd * (v_d - v) + b.kp * (q_d - q))


class PDGravity(Controller):
    """τ = Kp e + Kd ė + g(q)."""

    name = "pd-gravity"
    gain_names = ("kp", "kd")
    gain_units = {"kp": "N·m/rad", "kd": "N·m·s/rad"}

    def __init__(self, robot: Robot, kp=4.0, kd=4.0):
        super().__init__(robot)
        self.set_gains(kp=kp, kd=kd)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        e = pin.difference(self.model, q, ref.q)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        return self._kp(e) + self._kd(ref.v - v) + g

    @staticmethod
    def compute_batch(b, q, v, q_d, v_d, a_d) -> np.ndarray:
        return b.kp * (q_d - q) + b.kd * (v_d - v) + b.gravity(q)


class PIDGravity(WithIntegral, Controller):
    """τ = Kp e + Ki ∫e dt + Kd ė + g(q), the integral updated as in the report.

    ``anti_windup`` is ``None`` (default), ``"clamp"`` or ``"back-calculation"`` against
    ``torque_limit`` [N·m] (default: the URDF's effort limits, none where absent); see
    :class:`~stack.controllers.base.ErrorIntegral`.
    """

    name = "pid-gravity"
    gain_names = ("kp", "ki", "kd")
    gain_units = {"kp": "N·m/rad", "ki": "N·m/(rad·s)", "kd": "N·m·s/rad"}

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
        self.set_gains(kp=kp, ki=ki, kd=kd)
        self._make_integral(robot.nv, anti_windup, torque_limit, tracking_time)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        e = pin.difference(self.model, q, ref.q)
        integral = self.integral
        integral.add(e, self.dt)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        tau = self._kp(e) + self._kd(ref.v - v) + self._ki(integral.value) + g
        if integral.wound_up(tau):
            tau = integral.unwind(tau, e, self.ki, self.dt)
        return tau

    @staticmethod
    def compute_batch(b, q, v, q_d, v_d, a_d) -> np.ndarray:
        e = q_d - q
        b.integral += e * b.dt
        return b.kp * e + b.kd * (v_d - v) + b.ki * b.integral + b.gravity(q)
