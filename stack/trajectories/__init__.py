"""Reference trajectories with exact first and second time derivatives.

Joint-space (generic vector) trajectories live in :mod:`stack.trajectories.joint`, task-space
ones in :mod:`stack.trajectories.task`; all share the :class:`Trajectory` interface.
"""

from stack.trajectories.base import Sample, Trajectory
from stack.trajectories.joint import Cubic, MinimumJerk, Quintic, Sine, ViaPoints, report_joint_sine
from stack.trajectories.task import Circle, FixedOrientation, Line, report_circle

__all__ = [
    "Circle",
    "Cubic",
    "FixedOrientation",
    "Line",
    "MinimumJerk",
    "Quintic",
    "Sample",
    "Sine",
    "Trajectory",
    "ViaPoints",
    "report_circle",
    "report_joint_sine",
]
