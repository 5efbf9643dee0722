"""A Pinocchio-based control stack for URDF arms: models, task spaces, trajectories,
controllers, simulation, logs and plots.

``Robot`` and ``load_robot`` are imported from :mod:`stack.model.robot` on first use, so
importing a light submodule (``stack.plots``, ``stack.cli.plot_child``) does not import
Pinocchio: the main job's plotting process forks before it and imports only matplotlib.
"""

from stack.errors import (
    FrameNotFound,
    InvalidArgument,
    MeshNotFound,
    NotConverged,
    RobotLoadError,
    SimulationDiverged,
    StackError,
    UnknownName,
    UnknownRobot,
    Unreachable,
    ViewerError,
)

__version__ = "0.1.0"

__all__ = [
    "FrameNotFound",
    "InvalidArgument",
    "MeshNotFound",
    "NotConverged",
    "Robot",
    "RobotLoadError",
    "SimulationDiverged",
    "StackError",
    "UnknownName",
    "UnknownRobot",
    "Unreachable",
    "ViewerError",
    "__version__",
    "load_robot",
]


def __getattr__(name: str):
    if name in ("Robot", "load_robot"):
        from stack.model import robot

        return getattr(robot, name)
    raise AttributeError(f"module 'stack' has no attribute {name!r}")
