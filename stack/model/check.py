"""Plain-words checks of a robot description, run at load time.

Each finding is a :class:`Finding` with a level (``"info"``, ``"warning"`` or ``"error"``) and a
message a user can act on. :func:`check_model` returns the warnings and errors of

* the Pinocchio model: joints that move no mass (M singular), and a planar arm whose joint
  axes are parallel to gravity;
* the URDF text (:mod:`stack.model.urdf_inspect`, one place for each rule): mimic joints, moved
  links without mass, joints without effort limits, and mesh URIs that resolve to no file.
  URDF findings about joints that are not in the model (locked out) are left out, and a
  massless link is not reported again when its joint is already reported as moving no mass.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from stack.model.findings import Finding
from stack.model.joint_axes import PARALLEL_TOL, planar_axis
from stack.model.urdf_inspect import inspect_items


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


def _dofs(model: pin.Model, j: int) -> slice:
    """The velocity indices of joint ``j``."""
    return slice(model.joints[j].idx_v, model.joints[j].idx_v + model.joints[j].nv)


SINGULAR_TOL = 1e-12  # a diagonal entry of M below this share of the largest is zero [-]


def massless_joints(model: pin.Model, data: pin.Data, q: np.ndarray) -> list[str] | None:
    """The joints whose diagonal entry of M(q) is zero (they move no mass or inertia about
    their axis); an empty list when M(q) is singular otherwise; None when it is positive
    definite (forward dynamics is defined at q)."""
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    diag = np.diag(M)
    zero = diag <= SINGULAR_TOL * max(1.0, float(np.max(np.abs(diag), initial=0.0)))
    names = []
    for j in range(1, model.njoints):
        if np.any(zero[_dofs(model, j)]):
            names.append(model.names[j])
    if names:
        return names
    try:
        np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return []
    return None


def require_dynamics(robot, q: np.ndarray) -> None:
    """Raise RobotLoadError when M(q) is singular: a torque law's plant cannot be simulated
    (forward dynamics undefined), which would end as a NaN divergence at the first step."""
    from stack.errors import RobotLoadError

    model = robot.model
    data = model.createData()
    M = pin.crba(model, data, q)
    g = pin.computeGeneralizedGravity(model, data, q)
    overflowing = ~(np.isfinite(np.diag(M)) & np.isfinite(g))
    if np.any(overflowing):
        named = ", ".join(
            repr(model.names[j])
            for j in range(1, model.njoints)
            if np.any(overflowing[_dofs(model, j)])
        )
        heaviest = max(range(1, model.njoints), key=lambda j: model.inertias[j].mass)
        raise RobotLoadError(
            f"{robot.name}: the dynamics overflow at the start configuration (M(q) or the "
            f"gravity torque g(q) is not finite at joint(s) {named}); the numbers are too large "
            f"to compute with: check the <mass> and <inertia> magnitudes (the heaviest body, "
            f"moved by joint {model.names[heaviest]!r}, has {model.inertias[heaviest].mass:g} kg)"
        )
    joints = massless_joints(model, data, q)
    if joints is None:
        return
    if joints:
        named = ", ".join(repr(j) for j in joints)
        raise RobotLoadError(
            f"{robot.name}: joint(s) {named} move no mass or inertia about their axis, so the "
            "mass matrix M(q) is singular at the start and forward dynamics is undefined; give "
            f"the links they move an <inertial> with mass > 0, lock them (--lock "
            f"{joints[0]}), or pick a kinematic law (see --list-controllers)"
        )
    raise RobotLoadError(
        f"{robot.name}: the mass matrix M(q) is singular at the start configuration, so forward "
        "dynamics is undefined; check the links' <inertial> elements"
    )


def require_finite(model: pin.Model, source: str) -> None:
    """Raise RobotLoadError when Pinocchio's model holds numbers that are not finite although
    each URDF value was (say a lever of 1e308 m, whose square overflows): the joint and the
    links whose numbers are too large to compute with."""
    from stack.errors import RobotLoadError

    for j in range(1, model.njoints):
        inertia_ok = np.all(np.isfinite(model.inertias[j].matrix()))
        placement_ok = np.all(np.isfinite(model.jointPlacements[j].homogeneous))
        if inertia_ok and placement_ok:
            continue
        links = [
            f.name for f in model.frames if f.parentJoint == j and f.type == pin.FrameType.BODY
        ]
        what = "the inertia of the links it moves" if not inertia_ok else "its placement"
        raise RobotLoadError(
            f"URDF {source!r} is not a valid arm: joint {model.names[j]!r}: {what} "
            f"({', '.join(map(repr, links)) or 'none named'}) overflows: its numbers are too "
            "large to compute with (check the <origin>, <mass> and <inertia> magnitudes)"
        )
