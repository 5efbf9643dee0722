"""Plain-words checks of a robot description, run at load time.

Each finding is a :class:`Finding` with a level (``"info"``, ``"warning"`` or ``"error"``) and a
message a user can act on. :func:`check_model` returns the warnings and errors of

* the Pinocchio model: joints that move no mass (M singular), and a planar arm whose joint
  axes are parallel to gravity;
* the URDF text (:mod:`stack.urdf_inspect`, one place for each rule): mimic joints, moved
  links without mass, joints without effort limits, and mesh URIs that resolve to no file.
  URDF findings about joints that are not in the model (locked out) are left out, and a
  massless link is not reported again when its joint is already reported as moving no mass.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from stack.findings import Finding
from stack.joint_axes import PARALLEL_TOL, planar_axis
from stack.urdf_inspect import inspect_items


def _subtree_mass(model: pin.Model) -> np.ndarray:
    mass = np.array([model.inertias[j].mass for j in range(model.njoints)])
    for j in range(model.njoints - 1, 0, -1):
        mass[model.parents[j]] += mass[j]
    return mass


def check_model(
    model: pin.Model, urdf_xml: str, urdf_dir: Path, package_dirs: list[Path]
) -> list[Finding]:
    """Run every check on a built model and its URDF text; return the warnings and errors."""
    findings: list[Finding] = []
    subtree = _subtree_mass(model)
    massless_joints = set()
    for j in range(1, model.njoints):
        if subtree[j] <= 0.0:
            massless_joints.add(model.names[j])
            findings.append(
                Finding(
                    "warning",
                    f"joint {model.names[j]!r} moves no mass (every link after it has zero "
                    "mass), so the mass matrix M is singular and forward dynamics is undefined",
                )
            )
    model_joints = set(list(model.names)[1:])
    for item in inspect_items(urdf_xml, urdf_dir, package_dirs):
        if item.finding.level == "info":
            continue
        if item.rule in ("mimic", "effort") and item.joint not in model_joints:
            continue  # locked out of the model
        if item.rule == "inertial" and (
            item.joint not in model_joints or item.joint in massless_joints
        ):
            continue  # locked out, or already reported as moving no mass
        findings.append(item.finding)
    axis = planar_axis(model, min_revolute=2)
    gravity = model.gravity.linear
    if axis is not None and np.linalg.norm(gravity) > 0:
        g_dir = gravity / np.linalg.norm(gravity)
        if np.linalg.norm(np.cross(axis, g_dir)) < PARALLEL_TOL:
            findings.append(
                Finding(
                    "warning",
                    "all joint axes are parallel to gravity: the arm moves in a horizontal plane "
                    "and g(q) is zero; rotate the joints if the arm should work in a vertical "
                    "plane",
                )
            )
    return findings
