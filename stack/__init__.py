"""A Pinocchio-based control stack for URDF arms: models, task spaces, trajectories,
controllers, simulation, logs and plots."""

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
from stack.robot import Robot, load_robot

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
