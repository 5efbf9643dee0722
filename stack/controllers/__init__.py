"""The controller ladder behind one interface (:class:`Controller`), on one registry.

- :mod:`~stack.controllers.base`: the interface a law implements; :mod:`.kinematic`,
  :mod:`.joint`, :mod:`.task`, :mod:`.cascade`: the laws, each a Python body;
- :mod:`~stack.controllers.registry`: one row per law (:data:`LAWS`) and
  :func:`make_controller`, which builds a law by name on a backend;
- :mod:`~stack.controllers.kernels`: the optional compiled kernels;
- :mod:`~stack.controllers.plugin`: laws a user brings (``file.py:Class``).
"""

from __future__ import annotations

from stack.controllers.base import BACKENDS, Controller
from stack.controllers.cascade import Backstepping
from stack.controllers.integral import ANTI_WINDUP, ErrorIntegral, WithIntegral
from stack.controllers.joint import ComputedTorque, FeedForward, PDGravity, PIDGravity
from stack.controllers.kinematic import KinematicOpenLoop, KinematicP, KinematicPI, ResolvedRate
from stack.controllers.posture import NullSpacePosture
from stack.controllers.registry import GAIN_FLAGS, LAWS, LawSpec, law, make_controller
from stack.controllers.task import (
    OperationalSpace,
    TaskController,
    TaskFeedForward,
    TaskPDGravity,
    TaskPIDGravity,
)
from stack.reference import Reference

__all__ = [
    "ANTI_WINDUP",
    "BACKENDS",
    "GAIN_FLAGS",
    "LAWS",
    "Backstepping",
    "ComputedTorque",
    "Controller",
    "ErrorIntegral",
    "FeedForward",
    "KinematicOpenLoop",
    "KinematicP",
    "KinematicPI",
    "LawSpec",
    "NullSpacePosture",
    "OperationalSpace",
    "PDGravity",
    "PIDGravity",
    "Reference",
    "ResolvedRate",
    "TaskController",
    "TaskFeedForward",
    "TaskPDGravity",
    "TaskPIDGravity",
    "WithIntegral",
    "law",
    "make_controller",
]
