"""Optional compiled kernels of the control laws: the same law, one C++ call per step.

A law is written once, in Python (its ``compute``). For the laws on the hot path, the C++
files beside this one (one per law family, ``law.hpp`` says which) hold the same arithmetic
against Pinocchio's C++ API, built into
``stack.controllers.kernels._laws`` when the package is installed with a working C++ compiler
(without one, the install skips it and every law runs its Python body). The tests hold every
kernel to its Python body step by step (``tests/test_kernels.py``); the registry
(:mod:`stack.controllers.registry`) says which laws have one (``kernel=True``). Two parts of
a law have one too, outside the registry: the mpc law's limit filter (``PARTS``, a ``Law``
whose step is ``filter``) and its solve (``MPCStep``, against crocoddyl's headers:
:func:`mpc_step_unavailable` says why it does not run), and the QP laws' collision rows
(``CollisionRows``, :meth:`stack.collision.distance.Collision.rows`); the laws use them where
they apply and say so (``compiled_parts``, shown in the law's name).

Choosing the backend (``make_controller(..., backend=...)``):

``"python"``    the Python body.
``"compiled"``  the kernel; InvalidArgument says why when there is none for this controller.
``"auto"``      the kernel where one applies, else the Python body: ``controller.backend``
                says which runs, :func:`why_not` why not.

A kernel applies when the extension is built for the Pinocchio that is running (it shares
Pinocchio's C++ types, so another version is refused rather than risked), ``STACK_PURE_PYTHON``
is not set, the law has a kernel, the controller is exactly the registered class (a subclass
may change what ``compute`` does), its task is a plain :class:`~stack.task_space.TaskSpace`,
anti-windup is off (it runs in Python only), and with collision rows it is a torque QP law
(or the mpc law's filter) whose rows are compiled too.

A kernel copies the model, task rows, posture and gains when it is built and keeps the
integral's array (updated in place, so ``controller.state`` sees it); it follows
``controller.set_gains`` and ``controller.reset``. It is not picklable: a sweep sends
scenarios to its workers, never built controllers.
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np
import pinocchio as pin

from stack.errors import InvalidArgument
from stack.task_space import RCOND, TaskSpace


def _load():
    """(the extension module, None) or (None, why it is not used)."""
    if os.environ.get("STACK_PURE_PYTHON"):
        return None, "STACK_PURE_PYTHON is set"
    if importlib.util.find_spec(f"{__name__}._laws") is None:
        if importlib.util.find_spec(f"{__name__}._no_kernels") is not None:
            from stack.controllers.kernels._no_kernels import REASON

            return None, REASON
        return None, (
            "the compiled kernels are not built (the install found no working C++ compiler); "
            "with g++, reinstall to build them: pip install -e ."
        )
    try:
        from stack.controllers.kernels import _laws
    except ImportError as exc:
        return None, (f"the compiled kernels do not load ({exc}); rebuild them, without the "
                      "kept build: rm -rf build/kernel-cache && pip install -e .")
    if _laws.PINOCCHIO_VERSION != pin.__version__:
        return None, (
            f"the compiled kernels were built for Pinocchio {_laws.PINOCCHIO_VERSION} but "
            f"{pin.__version__} is running; either pip install pin=={_laws.PINOCCHIO_VERSION}, "
            "or rebuild against the running one: pip install scikit-build-core cmeel-eigen "
            "'cmeel-urdfdom[build]' && pip install --no-build-isolation -e ."
        )
    return _laws, None


EXTENSION, UNAVAILABLE = _load()
#: the laws with a kernel in the built extension, and the parts of a law with one (the mpc
#: law's limit filter, ``PARTS``); empty when it is not usable
NAMES = frozenset(EXTENSION.NAMES + getattr(EXTENSION, "PARTS", ())
                  if EXTENSION is not None else ())


def why_not(controller, law_class: type) -> str | None:
    """Why ``controller`` (built as ``law_class``) cannot run a kernel; None if it can.

    What the controller asks for is checked first, so that its reason is the same on every
    machine; then whether the kernels are there.
    """
    name = law_class.name
    if type(controller) is not law_class:
        return f"{type(controller).__name__} subclasses {name!r}: only its Python body is known"
    task = getattr(controller, "task", None)
    if task is not None and type(task) is not TaskSpace:
        return f"the task is a {type(task).__name__}, not a TaskSpace"
    integral = getattr(controller, "integral", None)
    if integral is not None and integral.mode != "none":
        return f"anti-windup {integral.mode!r} runs only in the Python body"
    avoidance = getattr(controller, "avoidance", None)
    if avoidance is not None and name not in QP_LAWS:
        return ("with collision rows (stack.controllers.avoidance) its step runs in Python "
                "(the rows themselves compiled where the kernels have them: 'compiled: "
                "collision rows' in its name)")
    if EXTENSION is None:
        return UNAVAILABLE
    if avoidance is not None and avoidance.collision.kernel is None:
        return ("its collision rows have no compiled kernel (no pairs, or kernels built "
                "from older sources): its step runs in Python")
    if name not in NAMES:
        return f"the built kernels have none for {name!r} (built from older kernel sources?)"
    posture = getattr(controller, "posture", None)
    if posture is not None and posture.target not in getattr(EXTENSION, "POSTURE_TARGETS",
                                                             ("home",)):
        return (f"the null-space posture follows the {posture.target}'s joints, which the "
                "built kernels do not (their posture pulls towards a fixed q_home)")
    if name in QP_LAWS:
        return proxsuite_mismatch()
    return None


#: the laws (and parts) whose kernel holds a copy of ProxQP's solver (compiled from its headers)
QP_LAWS = frozenset({"qp-computed-torque", "qp-inverse-dynamics", "mpc-filter"})


def proxsuite_mismatch() -> str | None:
    """Why the QP laws' kernels are not used with the ProxQP that is installed (None: the
    version they were compiled with, so that they solve as the Python body's ProxQP does; or
    an installed ProxQP without package metadata, whose version cannot be read)."""
    from importlib.metadata import PackageNotFoundError, version

    built = getattr(EXTENSION, "PROXSUITE_VERSION", None)
    try:
        running = version("proxsuite")
    except PackageNotFoundError:
        return None
    if built == running:
        return None
    return (f"the QP kernels were compiled with ProxQP {built} but {running} is installed; "
            "rebuild them against it: pip install scikit-build-core cmeel-eigen "
            "'cmeel-urdfdom[build]' && pip install --no-build-isolation -e .")


def mpc_step_unavailable() -> str | None:
    """Why the mpc law's solve does not run compiled (kernels/mpc.cpp; None: it does): the
    kernels not built or not loaded, built without crocoddyl's headers, or against another
    crocoddyl than the running one (the kernel shares its C++ types, so it is refused rather
    than risked)."""
    if EXTENSION is None:
        return UNAVAILABLE
    built = getattr(EXTENSION, "CROCODDYL_VERSION", None)
    if built is None:
        return "the kernels were built without crocoddyl's headers (no compiled mpc solve)"
    import crocoddyl

    if crocoddyl.__version__ != built:
        return (f"the mpc solve was compiled with crocoddyl {built} but {crocoddyl.__version__} "
                "is running; rebuild: pip install -e .")
    return None


def params(controller) -> dict:
    """What a kernel copies from ``controller``: gains, period, task rows, posture, integral."""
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
        out["posture"] = {"q_home": posture.q_home, "kp": posture.kp, "kd": posture.kd,
                          "target": posture.target}
    integral = getattr(controller, "integral", None)
    if integral is not None:
        out["integral"] = integral.value
    extra = getattr(controller, "kernel_params", None)
    if extra is not None:  # what only this law's kernel reads (the QP laws' limits, settings)
        out.update(extra())
    return out


def build(controller, law_class: type):
    """The compiled kernel of ``controller``; raises InvalidArgument saying why there is none."""
    reason = why_not(controller, law_class)
    if reason is not None:
        raise InvalidArgument(f"no compiled kernel for {law_class.name!r}: {reason}")
    return EXTENSION.Law(controller.model, law_class.name, params(controller))
