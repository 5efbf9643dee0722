"""The error integral of the PID laws, ∫e dt, with the report's update order and anti-windup."""

from __future__ import annotations

import numpy as np

from stack._checks import as_vector
from stack.errors import InvalidArgument

ANTI_WINDUP = ("none", "clamp", "back-calculation")


class ErrorIntegral:
    """∫e dt for the PID laws, with the report's update order and optional anti-windup.

    The report adds e·dt to the integral *before* computing the torque of the same step
    (``ei = ei + q_tilda*dt; tau = ... + Ki*ei``); :meth:`add` does the same.

    Anti-windup (off by default, so the report's runs are reproduced):

    ``clamp``  conditional integration: a joint-space integral takes a step's increment back
               on every axis whose command saturates while the error pushes further into the
               saturation; a task-space integral takes it back on every axis whenever any joint
               torque saturates (joint saturation has no one task axis to blame).
    ``back-calculation``  the integral is bled by Ki⁻¹ (τ_sat − τ_cmd)·dt / T_t (mapped to task
               space by (Jᵀ)⁺ for a task-space integral), T_t = ``tracking_time`` [s].

    Both need the torque limit [N·m] the controller saturates against.
    """

    def __init__(self, size: int, mode: str | None, limit, nv: int, tracking_time: float = 0.1):
        mode = mode or "none"
        if mode not in ANTI_WINDUP:
            raise InvalidArgument(
                f"unknown anti-windup {mode!r}; valid choices: {', '.join(ANTI_WINDUP)}"
            )
        if mode != "none" and limit is None:
            raise InvalidArgument(f"anti-windup {mode!r} needs a torque limit")
        if tracking_time <= 0:
            raise InvalidArgument(f"tracking_time must be positive [s], got {tracking_time}")
        self.mode = mode
        self.limit = None if limit is None else as_vector("torque_limit", limit, nv)
        self.tracking_time = float(tracking_time)
        self._value = np.zeros(size)

    @property
    def value(self) -> np.ndarray:
        """∫e dt; one array for the life of the integral (a compiled kernel updates it in place)."""
        return self._value

    @value.setter
    def value(self, new) -> None:
        self._value[...] = new

    def reset(self) -> None:
        self._value[...] = 0.0

    def add(self, e: np.ndarray, dt: float) -> None:
        self._value += e * dt

    def wound_up(self, tau: np.ndarray) -> bool:
        return self.mode != "none" and bool(np.any(np.abs(tau) > self.limit))

    def unwind(self, tau, e, ki, dt, J=None) -> np.ndarray:
        """Anti-windup for a command ``tau`` beyond the limits; returns the torque to command.

        ``e`` is this step's error, ``ki`` the integral gain matrix, ``J`` the task Jacobian
        for a task-space integral (None for a joint-space one).
        """
        limit = self.limit
        if self.mode == "clamp":
            if J is None:
                pushing = (np.abs(tau) > limit) & (np.sign(e) == np.sign(tau))
                undo = np.where(pushing, e * dt, 0.0)
                self.value -= undo
                return tau - ki @ undo
            self.value -= e * dt
            return tau - J.T @ (ki @ (e * dt))
        excess = np.clip(tau, -limit, limit) - tau
        if J is not None:  # the task-space share of the excess torque
            excess = np.linalg.lstsq(J.T, excess, rcond=None)[0]
        self.value += np.linalg.solve(ki, excess) * (dt / self.tracking_time)
        return tau


class WithIntegral:
    """reset and state of a law whose ∫e dt is an :class:`ErrorIntegral` in ``self.integral``.

    ``torque_limit`` None with anti-windup on means the URDF's limits (none where absent).
    """

    def _make_integral(self, size, anti_windup, torque_limit, tracking_time) -> None:
        if anti_windup not in (None, "none") and torque_limit is None:
            torque_limit = self.robot.torque_limit
        self.integral = ErrorIntegral(size, anti_windup, torque_limit, self.robot.nv, tracking_time)

    def reset(self, dt: float) -> None:
        super().reset(dt)
        self.integral.reset()

    @property
    def state(self):
        return {"integral": self.integral.value.copy()}
