"""The collision flags (``--obstacle``, ``--scene``, ``--safety-margin``, ``--self-collision``)
and the scenario fields they set (:mod:`stack.collision`; docs/obstacles.md)."""

from __future__ import annotations

import argparse
import math

from stack.collision.obstacles import FORMS
from stack.errors import InvalidArgument


def add_collision_arguments(group: argparse._ArgumentGroup) -> None:
    """Add the collision flags to an argument group (the "simulation" one)."""
    group.add_argument(
        "--obstacle", metavar="SHAPE:VALUES", action="append",
        help=f"a world obstacle (repeatable): {FORMS}; the run reports its distances to the arm "
             "(log.npz d_min, summary.json metrics.collision)")
    group.add_argument("--scene", metavar="FILE",
                       help="a JSON file of obstacles (docs/obstacles.md has its format)")
    group.add_argument(
        "--safety-margin", metavar="D",
        help="the distance [m] the arm should keep from obstacles and itself: what "
             "metrics.collision's time_below_margin counts (default 0.01)")
    group.add_argument("--self-collision", action="store_true", default=None,
                       help="check the arm against itself (on with any obstacle or scene)")


def collision_changes(args) -> dict:
    """The Scenario fields the collision flags given set."""
    changes: dict = {}
    if getattr(args, "obstacle", None):
        changes["obstacles"] = tuple(args.obstacle)
    if getattr(args, "scene", None) is not None:
        changes["scene"] = args.scene
    if getattr(args, "self_collision", None):
        changes["self_collision"] = True
    text = getattr(args, "safety_margin", None)
    if text is not None:
        try:
            margin = float(text)
        except ValueError:
            margin = math.nan
        if not (math.isfinite(margin) and margin >= 0):
            raise InvalidArgument(f"--safety-margin {text!r}: give a distance ≥ 0 [m], e.g. 0.01")
        changes["safety_margin"] = margin
    return changes
