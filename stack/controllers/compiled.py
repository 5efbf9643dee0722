"""The compiled bodies of the control laws (``laws.cpp``), bound to controllers where they apply.

Each law is written twice: in Python (the ``compute`` methods, the readable reference) and in
C++ against Pinocchio (``stack.controllers._laws``, built when the package is installed), so
that a control step costs about what its Pinocchio calls cost rather than a dozen NumPy calls
more. The tests hold the two to the same numbers. A controller runs its compiled body when

- the extension is built for the Pinocchio that is running (the C++ shares Pinocchio's types,
  so a different version is refused rather than risked),
- ``STACK_PURE_PYTHON`` is not set in the environment, and
- its law has a compiled body with the options asked for (anti-windup runs in Python), and
- it is the registered class itself with a plain :class:`~stack.task_space.TaskSpace` (a
  subclass may change what ``compute`` does; only its Python body knows).

The compiled body copies the model, task, posture and integral array at construction and
follows later assignments of gains and ``dt``; assigning the others raises, and in-place
edits of them (``posture.q_home[:] = …``) are not seen: build a new controller instead.
Copies and pickles build their own compiled body.

Otherwise it runs the Python body: same results, slower. ``compiled=True`` at construction
makes that an error instead; ``compiled=False`` asks for the Python body.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pinocchio as pin

from stack.errors import InvalidArgument
from stack.task_space import RCOND, TaskSpace


def _load():
    """(the extension module, None) or (None, why it is not used)."""
    if os.environ.get("STACK_PURE_PYTHON"):
        return None, "STACK_PURE_PYTHON is set"
    try:
        from stack.controllers import _laws
    except ImportError as exc:
        return None, f"the compiled laws are not built ({exc}); reinstall: pip install -e ."
    if _laws.PINOCCHIO_VERSION != pin.__version__:
        return None, (
            f"the compiled laws were built for Pinocchio {_laws.PINOCCHIO_VERSION} but "
            f"{pin.__version__} is running; either pip install pin=={_laws.PINOCCHIO_VERSION}, "
            "or rebuild against the running one: pip install scikit-build-core cmeel-eigen "
            "'cmeel-urdfdom[build]' && pip install --no-build-isolation -e ."
        )
    return _laws, None


LAWS, UNAVAILABLE = _load()
# the laws laws.cpp implements (the others are one Pinocchio call or a copy in Python already)
COMPILED_LAWS = frozenset(LAWS.NAMES if LAWS is not None else ())
_warned = LAWS is not None or bool(os.environ.get("STACK_PURE_PYTHON"))  # nothing to warn of


def why_not(controller) -> str | None:
    """Why ``controller`` cannot run a compiled body (None if it can)."""
    if LAWS is None:
        return UNAVAILABLE
    if controller.name not in COMPILED_LAWS:
        return f"controller {controller.name!r} has no compiled body"
    from stack.controllers import CONTROLLERS  # (the registry imports this module's users)

    if type(controller) is not CONTROLLERS[controller.name]:
        # a subclass may change compute or what it calls: only its Python body is known
        return f"{type(controller).__name__} subclasses {controller.name!r}"
    task = getattr(controller, "task", None)
    if task is not None and type(task) is not TaskSpace:
        return f"the task is a {type(task).__name__}, not a TaskSpace"
    integral = getattr(controller, "integral", None)
    if integral is not None and integral.mode != "none":
        return f"anti-windup {integral.mode!r} runs only in the Python body"
    return None


def params(controller) -> dict:
    """What the compiled body needs from ``controller``: gains, task rows, posture, integral."""
    out = {
        "dt": float(controller.dt),
        "rcond": RCOND,
        "gains": [(name, np.asarray(getattr(controller, name))) for name in controller.gain_names],
    }
    task = getattr(controller, "task", None)
    if task is not None:
        out.update(frame_id=task.frame_id, pose=task.kind == "pose", S=task.S)
    posture = getattr(controller, "posture", None)
    if posture is not None:
        out["posture"] = {"q_home": posture.q_home, "kp": posture.kp, "kd": posture.kd}
    integral = getattr(controller, "integral", None)
    if integral is not None:
        out["integral"] = integral.value
    return out


def attach(controller, compiled: bool | None):
    """The compiled body for ``controller`` (None: it runs in Python); see the module docstring."""
    global _warned
    if compiled is False:
        return None
    reason = why_not(controller)
    if reason is not None:
        if compiled:
            raise InvalidArgument(f"no compiled body for {controller.name!r}: {reason}")
        if not _warned:
            _warned = True
            warnings.warn(f"control laws run in Python (slower): {reason}", stacklevel=3)
        return None
    return LAWS.Law(controller.model, controller.name, params(controller))
