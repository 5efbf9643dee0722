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

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin


class Finding(NamedTuple):
    level: str  # "info", "warning" or "error"
    message: str

    def __str__(self) -> str:
        return f"{self.level}: {self.message}"


def mesh_uris(urdf_xml: str) -> list[str]:
    """Every mesh ``filename`` of the URDF's visual and collision elements, in order."""
    root = ET.fromstring(urdf_xml)
    return [m.get("filename", "") for m in root.iter("mesh")]


def resolve_mesh_uri(uri: str, urdf_dir: Path, package_dirs: list[Path]) -> Path | None:
    """The file a mesh URI names, or None.

    ``package://pkg/rest`` is looked for as ``DIR/pkg/rest`` in each package directory (the
    directory that holds the package folder, as in ROS and Pinocchio), then as ``DIR/rest``;
    ``file://`` and plain paths are absolute or relative to the URDF's folder.
    """
    if uri.startswith("package://"):
        rest = uri[len("package://") :]
        _, _, inside = rest.partition("/")
        for directory in package_dirs:
            for candidate in (Path(directory) / rest, Path(directory) / inside):
                if candidate.is_file():
                    return candidate
        return None
    path = Path(uri[len("file://") :] if uri.startswith("file://") else uri)
    path = path if path.is_absolute() else urdf_dir / path
    return path if path.is_file() else None


def unresolved_meshes(urdf_xml: str, urdf_dir: Path, package_dirs: list[Path]) -> list[str]:
    """The distinct mesh URIs that resolve to no file."""
    seen: dict[str, None] = {}
    for uri in mesh_uris(urdf_xml):
        if uri not in seen and resolve_mesh_uri(uri, urdf_dir, package_dirs) is None:
            seen[uri] = None
    return list(seen)


def _subtree_mass(model: pin.Model) -> np.ndarray:
    mass = np.array([model.inertias[j].mass for j in range(model.njoints)])
    for j in range(model.njoints - 1, 0, -1):
        mass[model.parents[j]] += mass[j]
    return mass


def revolute_axes_world(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """World direction of each revolute degree of freedom's axis at ``q``, shape (k, 3).

    Read from the angular rows of the world-frame joint Jacobian (a revolute column's angular
    part is its unit axis); prismatic columns, with zero angular part, are left out.
    """
    J = pin.computeJointJacobians(model, model.createData(), q).reshape(6, model.nv)  # nv = 1: 1-D
    angular = J[3:, :].T
    return angular[np.linalg.norm(angular, axis=1) > 0.5]


def check_model(
    model: pin.Model, urdf_xml: str, urdf_dir: Path, package_dirs: list[Path]
) -> list[Finding]:
    """Run every check on a built model and its URDF text; return the warnings and errors."""
    from stack.urdf_inspect import inspect_items  # imports this module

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
    axes = revolute_axes_world(model, pin.neutral(model))
    gravity = model.gravity.linear
    if len(axes) >= 2 and np.linalg.norm(gravity) > 0:
        parallel = np.all(np.linalg.norm(np.cross(axes, axes[0]), axis=1) < 1e-9)
        g_dir = gravity / np.linalg.norm(gravity)
        if parallel and np.linalg.norm(np.cross(axes[0], g_dir)) < 1e-9:
            findings.append(
                Finding(
                    "warning",
                    "all joint axes are parallel to gravity: the arm moves in a horizontal plane "
                    "and g(q) is zero; rotate the joints if the arm should work in a vertical "
                    "plane",
                )
            )
    return findings
