"""The one interface every control law implements.

A law is a subclass of :class:`Controller` with a ``compute`` method: its Python body, the
readable statement of the law. The runner calls :meth:`Controller.reset` once with the control
period, then, at each control step k, the callable :attr:`Controller.step` with the time, the
measured state and the reference sample (:class:`~stack.reference.Reference`). The command is
joint torques [N·m] for torque controllers (``command == "torque"``) and joint velocities
[rad/s] for kinematic controllers (``command == "velocity"``).

Backends. ``step`` is ``compute`` itself unless the controller holds a compiled kernel in its
``kernel`` attribute (an ordinary attribute, set by
:func:`~stack.controllers.registry.make_controller` with ``backend="auto"`` or
``"compiled"``; see :mod:`stack.controllers.kernels`): then ``step`` is the kernel's
``compute``, the same law in C++. :attr:`Controller.backend` says which runs. The kernel copies
the model, the task and the posture when it is built and follows the gains and the period
through :meth:`Controller.set_gains` and :meth:`Controller.reset`, the only ways to change
them: each name in ``gain_names`` is a read-only attribute (a :class:`Gain`), and so is
``dt``, so an assignment cannot leave the two bodies apart. Change anything else by building a
new controller.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from stack._checks import as_gain
from stack.errors import InvalidArgument
from stack.model.robot import Robot
from stack.reference import Reference

BACKENDS = ("auto", "compiled", "python")
COMMANDS = ("torque", "velocity")


class Gain:
    """A gain of a law, read as its (n, n) matrix; it is set with ``set_gains`` only.

    :class:`Controller` puts one on the class for each name in ``gain_names``.
    """

    def __set_name__(self, owner, name: str) -> None:
        self.name = name

    def __get__(self, controller, owner=None):
        if controller is None:
            return self
        try:
            return controller._gain_matrices[self.name]
        except (AttributeError, KeyError):
            raise AttributeError(
                f"gain {self.name} of {type(controller).__name__} is not set: its __init__ "
                f"calls super().__init__(robot), then set_gains({self.name}=...)"
            ) from None

    def __set__(self, controller, value) -> None:
        raise InvalidArgument(
            f"{type(controller).__name__}.{self.name} is set with set_gains({self.name}=...), "
            "which checks it and keeps a compiled kernel in step"
        )


class Controller(ABC):
    """Base of every control law.

    Class attributes
    ----------------
    name : the law's name (``--controller NAME`` for the registered laws).
    command : ``"torque"`` or ``"velocity"``.
    space : ``"joint"`` or ``"task"``: a task law is built with a task space, ``(robot, task)``.
    needs : the reference fields it reads, e.g. ``("q", "v", "a")``.
    gain_names : its gains, the constructor arguments :meth:`set_gains` sets.
    gain_units : each gain's unit, e.g. ``{"kp": "1/s²"}``, for labels (may be left empty).
    takes_posture : its constructor takes ``kp_posture``, ``kd_posture`` (a redundant arm's
        posture gains, which the arm's defaults then give).
    uses_limits : its constructor takes ``limits`` (:class:`~stack.model.limits.JointLimits`), which
        a run gives as the plant's.
    """

    name: str = ""
    command: str = "torque"
    space: str = "joint"
    needs: tuple[str, ...] = ("q", "v", "a")
    gain_names: tuple[str, ...] = ()
    gain_units: dict[str, str] = {}
    takes_posture: bool = False
    uses_limits: bool = False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for name in cls.gain_names:  # read-only gain attributes (set_gains sets them)
            if not isinstance(getattr(cls, name, None), Gain):
                gain = Gain()
                gain.__set_name__(cls, name)
                setattr(cls, name, gain)

    def __init__(self, robot: Robot):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()  # the controller's own work buffer
        self._dt = 0.0
        self._gain_matrices: dict[str, np.ndarray] = {}
        self.kernel = None  # a compiled kernel of this law, or None: compute runs in Python
        # a Friction whose model_torque step adds to the command (--compensate-friction), of
        # the measured velocity or of the reference's ("measured" or "reference")
        self.friction_compensation = None
        self.friction_compensation_from = "measured"

    # ------------------------------------------------------------------ the law
    @abstractmethod
    def compute(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command at time ``t`` [s] for the measured state (q, v): the Python body."""

    @property
    def step(self) -> Callable[[float, np.ndarray, np.ndarray, Reference], np.ndarray]:
        """``compute`` on the chosen backend: the kernel's when there is one, else the Python
        body, plus ``friction_compensation.model_torque`` where that is set
        (``--compensate-friction``): of the measured v, or of the reference's v_d when
        ``friction_compensation_from`` is ``"reference"``. Take it once per run and call it
        at every step (the simulator does)."""
        kernel = self.kernel
        body = self.compute if kernel is None else kernel.compute
        friction = getattr(self, "friction_compensation", None)
        if friction is None:
            return body
        if getattr(self, "uses_limits", False):  # (the scenario refuses it before a run)
            raise InvalidArgument(
                f"friction compensation with {self.name!r}: it would be added outside the "
                "QP's torque bounds; pick a classic torque law")
        model_torque = friction.model_torque
        if getattr(self, "friction_compensation_from", "measured") == "reference":
            def feed_forward(t, q, v, ref):
                return body(t, q, v, ref) + model_torque(ref.v)

            return feed_forward

        def compensated(t, q, v, ref):
            return body(t, q, v, ref) + model_torque(v)

        return compensated

    @property
    def backend(self) -> str:
        """``"compiled"`` when a compiled kernel runs the law, ``"python"`` otherwise."""
        return "python" if self.kernel is None else "compiled"

    @property
    def dt(self) -> float:
        """The control period [s], set by :meth:`reset`."""
        return self._dt

    @dt.setter
    def dt(self, value) -> None:
        raise InvalidArgument("the control period is set by reset(dt), which starts a run")

    def reset(self, dt: float) -> None:
        """Start a run with control period ``dt`` [s]: clears internal state."""
        self._dt = float(dt)
        if self.kernel is not None:
            self.kernel.set_dt(self._dt)

    # ------------------------------------------------------------------ gains
    def gain_size(self, name: str) -> int:
        """The number of axes gain ``name`` acts on: the task's m for a task law, else nv."""
        return self.task.m if self.space == "task" else self.robot.nv

    def set_gains(self, *, any_sign: bool = False, **gains) -> None:
        """Set gains by name, each a scalar, a per-axis vector or a matrix (kept as a matrix).

        Validated as at construction: positive (a matrix symmetric positive definite), unless
        ``any_sign`` (any finite matrix of the right shape, to probe unstable gains as
        ``tests/test_stability.py`` does). All or none are set; a compiled kernel follows.
        Raises InvalidArgument for an unknown name, a wrong shape or sign.
        """
        unknown = [g for g in gains if g not in self.gain_names]
        if unknown:
            takes = ", ".join(self.gain_names) or "no gains"
            given = ", ".join(unknown)
            raise InvalidArgument(f"{type(self).__name__} takes {takes}; {given} given")
        checked = {name: as_gain(name, value, self.gain_size(name), any_sign=any_sign)
                   for name, value in gains.items()}
        for name, K in checked.items():
            self._gain_matrices[name] = K
            setattr(self, "_" + name, linear_map(K))  # x ↦ K·x at the least cost
            if self.kernel is not None:
                self.kernel.set_gain(name, K)

    @property
    def gains(self) -> dict[str, list]:
        """The gains as plain lists (diagonals where the matrix is diagonal), for logs."""
        out = {}
        for name in self.gain_names:
            K = getattr(self, name)
            out[name] = np.diag(K).tolist() if is_diagonal(K) else K.tolist()
        return out

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> dict[str, np.ndarray]:
        """Internal state (the integral of the error, where there is one)."""
        return {}

    def __repr__(self) -> str:
        def fmt(values):
            values = np.asarray(values)
            if values.ndim == 1 and np.all(values == values[0]):
                return f"{values[0]:g}"
            return np.array2string(values, precision=4, separator=", ")

        parts = [f"{k}={fmt(v)}" for k, v in self.gains.items()]
        compiled = getattr(self, "compiled_parts", ())  # parts of a Python law run compiled
        return (f"{type(self).__name__}({self.robot.name!r}{''.join(', ' + p for p in parts)}"
                + (f"; compiled: {', '.join(compiled)}" if compiled else "") + ")")


def is_diagonal(K: np.ndarray) -> bool:
    return np.count_nonzero(K - np.diag(np.diag(K))) == 0


def linear_map(K: np.ndarray):
    """x ↦ K·x at the least cost: elementwise by the diagonal when K is diagonal."""
    if is_diagonal(K):
        return np.diag(K).copy().__mul__
    return K.copy().__matmul__
