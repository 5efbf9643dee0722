"""The controller's own model of an arm, from another URDF of it (``--model-urdf``).

A law then computes with that file's inertias and friction (e.g. ``identify.py``'s
``identified.urdf``) while the plant stays the run's arm with its mismatch and effects: the
way to run a law on an identified model against the true plant.
"""

from __future__ import annotations

from stack.errors import InvalidArgument
from stack.model.robot import Robot, load_robot

__all__ = ["load_controller_model"]


def load_controller_model(robot: Robot, task, path: str | None) -> tuple:
    """(the arm of URDF ``path`` for a law, its task space of ``task``'s kind and frame),
    checked to be ``robot``'s arm: the same joints (names, in order, and configuration size),
    the same end-effector frame and gravity; (robot, task) themselves when ``path`` is None."""
    if path is None:
        return robot, task
    model = load_robot(path, package_dirs=list(robot.package_dirs), ee_frame=robot.ee_frame,
                       gravity=robot.gravity_enabled)
    if model.joint_names != robot.joint_names or model.nq != robot.nq:
        raise InvalidArgument(
            f"--model-urdf {path!r} has joints {model.joint_names}, the arm {robot.name!r} "
            f"{robot.joint_names}: give a URDF of the same arm (such as identify.py's "
            "identified.urdf)")
    if task is None:
        return model, None
    from stack.task_space import TaskSpace

    return model, TaskSpace(model, task.kind, task.frame)
