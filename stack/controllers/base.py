"""The one interface every control law implements.

A controller is built with its gains (validated: positive, a scalar, a per-axis vector or a
matrix) and the model it believes in; the runner calls :meth:`Controller.reset` once with the
control period, then :meth:`Controller.compute` at each control step k with the time, the
measured state and the reference sample. The command is joint torques [N·m] for torque
controllers (``command == "torque"``) and joint velocities [rad/s] for kinematic controllers
(``command == "velocity"``).

Most laws also have a compiled body (:mod:`stack.controllers.compiled`): built after
``__init__``, it replaces ``compute`` on the instance and follows every later change of a gain
or of ``dt``. Every constructor takes ``compiled=None`` (use it where it can run), ``True``
(require it) or ``False`` (run the Python body).
"""

from __future__ import annotations

from abc import ABCMeta, abstractmethod
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from stack._checks import as_gain, as_vector
from stack.controllers import compiled as _compiled
from stack.errors import InvalidArgument
from stack.robot import Robot


class Reference(NamedTuple):
    """The reference at one control step; fields a controller does not use may be None.

    q, v, a : joint position [rad], velocity [rad/s], acceleration [rad/s²].
    x, dx, ddx : task position [m], velocity [m/s], acceleration [m/s²].
    """

    q: np.ndarray | None = None
    v: np.ndarray | None = None
    a: np.ndarray | None = None
    x: np.ndarray | None = None
    dx: np.ndarray | None = None
    ddx: np.ndarray | None = None


class _WithCompiledBody(ABCMeta):
    """Builds a controller, then binds its compiled body (if any) as its ``compute``."""

    def __call__(cls, *args, compiled: bool | None = None, **kwargs):
        controller = super().__call__(*args, **kwargs)
        _bind_compiled_body(controller, compiled)
        return controller


# what the compiled body copies at construction (gains and dt it follows)
FIXED_WITH_COMPILED_BODY = frozenset({"robot", "model", "task", "posture", "integral"})


def _bind_compiled_body(controller, compiled: bool | None) -> None:
    core = _compiled.attach(controller, compiled)
    if core is not None:
        object.__setattr__(controller, "_core", core)
        object.__setattr__(controller, "compute", core.compute)


class Controller(metaclass=_WithCompiledBody):
    """Base of every control law.

    Class attributes
    ----------------
    name : the registry name (``--controller NAME``).
    command : ``"torque"`` or ``"velocity"``.
    space : ``"joint"`` or ``"task"``: which reference fields it reads.
    needs : the reference fields it reads, e.g. ``("q", "v", "a")``.
    """

    name: str = ""
    command: str = "torque"
    space: str = "joint"
    needs: tuple[str, ...] = ("q", "v", "a")
    gain_names: tuple[str, ...] = ()

    def __init__(self, robot: Robot):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()  # the controller's own work buffer
        self.dt = 0.0

    def _set_gains(self, size: int, **gains) -> None:
        """Validate each gain for ``size`` axes (scalar, per-axis vector or matrix) and keep it."""
        for name, value in gains.items():
            setattr(self, name, as_gain(name, value, size))

    def __setattr__(self, name: str, value) -> None:
        # a gain K keeps its map x ↦ K·x in _K (see `linear_map`), however it is set, and the
        # compiled body follows gains and dt
        if name in type(self).gain_names and name in self.__dict__:
            # a later change may be a scalar, vector or matrix as at construction; its sign is
            # not checked (the stability analysis probes negative gains this way)
            value = _gain_matrix(name, value, self.__dict__[name].shape[0])
        core = self.__dict__.get("_core")
        if core is not None and name in FIXED_WITH_COMPILED_BODY:
            raise InvalidArgument(
                f"{name} is fixed once the compiled body is built; build a new controller "
                "(or pass compiled=False)"
            )
        object.__setattr__(self, name, value)
        if name in type(self).gain_names:
            K = np.asarray(value, dtype=float)
            object.__setattr__(self, "_" + name, linear_map(K))
            if core is not None:
                core.set_gain(name, K)
        elif name == "dt" and core is not None:
            core.set_dt(value)

    def __getstate__(self) -> dict:
        # copies and pickles carry the Python state; a copy builds its own compiled body
        state = {k: v for k, v in self.__dict__.items() if k not in ("_core", "compute")}
        state["_compiled"] = "_core" in self.__dict__
        return state

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        was_compiled = state.pop("_compiled", False)
        self.__dict__.update(state)
        if was_compiled:
            _bind_compiled_body(self, None)

    @property
    def compiled(self) -> bool:
        """Whether ``compute`` runs the compiled body (False: the Python one)."""
        return "_core" in self.__dict__

    def reset(self, dt: float) -> None:
        """Start a run with control period ``dt`` [s]: clears internal state."""
        self.dt = float(dt)

    @abstractmethod
    def compute(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command at time ``t`` [s] for the measured state (q, v)."""

    @property
    def state(self) -> dict[str, np.ndarray]:
        """Internal state (the integral of the error, where there is one)."""
        return {}

    @property
    def gains(self) -> dict[str, list]:
        """The gains as plain lists (diagonals where the matrix is diagonal), for logs."""
        out = {}
        for name in self.gain_names:
            K = getattr(self, name)
            out[name] = np.diag(K).tolist() if is_diagonal(K) else K.tolist()
        return out

    def __repr__(self) -> str:
        def fmt(values):
            values = np.asarray(values)
            if values.ndim == 1 and np.all(values == values[0]):
                return f"{values[0]:g}"
            return np.array2string(values, precision=4, separator=", ")

        parts = [f"{k}={fmt(v)}" for k, v in self.gains.items()]
        return f"{type(self).__name__}({self.robot.name!r}{''.join(', ' + p for p in parts)})"


def _gain_matrix(name: str, value, size: int) -> np.ndarray:
    """A gain set on a built controller, as a (size, size) matrix; any sign."""
    K = np.asarray(value, dtype=float)
    if K.ndim == 0 or K.shape == (size,):
        return np.diag(np.broadcast_to(K, (size,))).copy()
    if K.shape != (size, size):
        raise InvalidArgument(
            f"gain {name} has shape {K.shape}, expected a scalar, ({size},) or ({size}, {size})"
        )
    return K


def is_diagonal(K: np.ndarray) -> bool:
    return np.count_nonzero(K - np.diag(np.diag(K))) == 0


def linear_map(K: np.ndarray):
    """x ↦ K·x at the least cost: elementwise by the diagonal when K is diagonal."""
    if is_diagonal(K):
        return np.diag(K).copy().__mul__
    return K.copy().__matmul__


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
        """∫e dt; one array for the life of the integral (a compiled body updates it in place)."""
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
