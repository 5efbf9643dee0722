"""The controller ladder behind one interface, and a registry to build them by name."""

from __future__ import annotations

from stack.controllers.base import Controller, Reference
from stack.controllers.cascade import Backstepping
from stack.controllers.joint import ComputedTorque, FeedForward, PDGravity, PIDGravity
from stack.controllers.kinematic import KinematicOpenLoop, KinematicP, KinematicPI, ResolvedRate
from stack.controllers.task import (
    OperationalSpace,
    TaskFeedForward,
    TaskPDGravity,
    TaskPIDGravity,
)
from stack.errors import InvalidArgument, UnknownName

CONTROLLERS: dict[str, type[Controller]] = {
    cls.name: cls
    for cls in (
        KinematicOpenLoop,
        KinematicP,
        KinematicPI,
        FeedForward,
        ComputedTorque,
        PDGravity,
        PIDGravity,
        ResolvedRate,
        TaskFeedForward,
        OperationalSpace,
        TaskPDGravity,
        TaskPIDGravity,
        Backstepping,
    )
}

DESCRIPTIONS = {
    "kinematic-open": "joint velocity = reference velocity (E1)",
    "kinematic-p": "joint velocity with P feedback (E2)",
    "kinematic-pi": "joint velocity with PI feedback (E3)",
    "feed-forward": "inverse dynamics of the joint reference, open loop (E5)",
    "computed-torque": "joint-space computed torque (E6)",
    "pd-gravity": "joint PD + gravity compensation",
    "pid-gravity": "joint PID + gravity compensation (E7)",
    "resolved-rate": "task-space resolved-rate kinematic control (E4)",
    "task-feed-forward": "task-space inverse dynamics of the reference, open loop (E9)",
    "operational-space": "task-space computed torque / operational-space control (E10)",
    "task-pd-gravity": "task-space PD + gravity compensation (E11)",
    "task-pid-gravity": "task-space PID + gravity compensation (E12)",
    "backstepping": "cascade / backstepping on task position and joint velocity (E8)",
}

# Which constructor argument each generic gain flag sets (backstepping: k1 ← kp, k2 ← kd).
GAIN_ARGS = {"backstepping": {"kp": "k1", "kd": "k2"}}


def controller_class(name: str) -> type[Controller]:
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise UnknownName("controller", name, CONTROLLERS) from None


def gain_flags(name: str) -> tuple[str, ...]:
    """The generic gain names (kp, kd, ki) a controller accepts."""
    cls = controller_class(name)
    inverse = {v: k for k, v in GAIN_ARGS.get(name, {}).items()}
    return tuple(inverse.get(g, g) for g in cls.gain_names)


def make_controller(name: str, robot, task=None, *, kp=None, kd=None, ki=None, **options):
    """Build controller ``name`` for ``robot`` (and ``task`` for task-space laws).

    Gains left None take the controller's defaults; a gain the controller does not use is an
    error (nothing the user asked for is silently dropped).
    """
    cls = controller_class(name)
    given = {k: v for k, v in (("kp", kp), ("kd", kd), ("ki", ki)) if v is not None}
    accepted = gain_flags(name)
    unused = [k for k in given if k not in accepted]
    if unused:
        takes = ", ".join(accepted) if accepted else "no gains"
        raise InvalidArgument(f"controller {name!r} takes {takes}; {', '.join(unused)} given")
    mapping = GAIN_ARGS.get(name, {})
    kwargs = {mapping.get(k, k): v for k, v in given.items()}
    kwargs.update({k: v for k, v in options.items() if v is not None})
    if cls.space == "task":
        if task is None:
            from stack.task_space import TaskSpace

            task = TaskSpace(robot)
        return cls(robot, task, **kwargs)
    return cls(robot, **kwargs)


__all__ = [
    "CONTROLLERS",
    "DESCRIPTIONS",
    "Backstepping",
    "ComputedTorque",
    "Controller",
    "FeedForward",
    "KinematicOpenLoop",
    "KinematicP",
    "KinematicPI",
    "OperationalSpace",
    "PDGravity",
    "PIDGravity",
    "Reference",
    "ResolvedRate",
    "TaskFeedForward",
    "TaskPDGravity",
    "TaskPIDGravity",
    "controller_class",
    "gain_flags",
    "make_controller",
]
