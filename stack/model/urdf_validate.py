"""Load-time validation of a URDF: what would make its model wrong is refused, in plain words.

:func:`validate_urdf` reads the XML (before Pinocchio builds anything) and raises
:class:`~stack.errors.RobotLoadError` naming every problem it finds (the first
:data:`MAX_LISTED`), for:

* numbers that are not finite (NaN, inf, text) in any ``origin``, ``axis``, ``mass``,
  ``inertia`` or ``limit``; an ``origin`` or ``axis`` without three values; a moving joint's
  zero axis;
* a negative mass (a zero one is a massless frame, as real URDFs have: the model check warns
  where it leaves the mass matrix singular); an inertia that is not positive semi-definite or
  breaks the triangle inequality of its principal moments (I₁ + I₂ ≥ I₃: no rigid body has
  it), within :data:`INERTIA_TOL` of its largest moment (at least :data:`INERTIA_FLOOR`). A
  point mass (zero inertia, or rounding about it) is valid;
* duplicate link or joint names, joints naming links that do not exist, a link moved by two
  joints or a chain that closes on itself (kinematic loops: a URDF describes a tree);
* floating and planar joints (a floating base is not supported: the stack controls fixed-base
  arms) and a model with no moving joint (nothing to control).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np

from stack.errors import RobotLoadError

MAX_LISTED = 5
INERTIA_TOL = 1e-9  # relative to the largest principal moment
# [kg·m²]: the least tolerance. Moments below it are rounding about a point mass (1 kg within
# 1 µm): the report's point-mass links, identified, come back as such noise (link1's moments
# 6.9e-17, 2.2e-16, 3.3e-16 on one machine, which a tolerance relative to them refused)
INERTIA_FLOOR = 1e-12
MOVING = ("revolute", "continuous", "prismatic")
UNSUPPORTED = ("floating", "planar")


def _floats(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(x) for x in text.split()]
    except ValueError:
        return [math.nan]


def _where(element: ET.Element, owner: str) -> str:
    return f"{owner} <{element.tag}>"


def _check_vector(problems: list, element, attribute: str, owner: str, *,
                  size: int = 3, nonzero: bool = False) -> None:
    if element is None or element.get(attribute) is None:
        return
    values = _floats(element.get(attribute))
    if len(values) != size:
        problems.append(f"{_where(element, owner)} {attribute}={element.get(attribute)!r} needs "
                     f"{size} numbers")
    elif not all(math.isfinite(v) for v in values):
        problems.append(f"{_where(element, owner)} {attribute}={element.get(attribute)!r} is not "
                     "finite")
    elif nonzero and not any(values):
        problems.append(f"{_where(element, owner)} {attribute} is the zero vector")


def _check_number(problems: list, element, attribute: str, owner: str, *,
                  non_negative: bool = False) -> float | None:
    if element is None or element.get(attribute) is None:
        return None
    values = _floats(element.get(attribute))
    value = values[0] if len(values) == 1 else math.nan
    if not math.isfinite(value):
        problems.append(f"{_where(element, owner)} {attribute}={element.get(attribute)!r} is not a "
                     "finite number")
        return None
    if non_negative and value < 0:
        problems.append(f"{owner} has mass {value:g} kg: a mass cannot be negative")
    return value


def _check_inertial(problems: list, link: ET.Element, owner: str) -> None:
    inertial = link.find("inertial")
    if inertial is None:
        return
    _check_vector(problems, inertial.find("origin"), "xyz", owner)
    _check_vector(problems, inertial.find("origin"), "rpy", owner)
    mass = inertial.find("mass")
    if mass is not None:
        _check_number(problems, mass, "value", owner, non_negative=True)
    inertia = inertial.find("inertia")
    if inertia is None:
        return
    values = []
    for name in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
        if inertia.get(name) is None:
            values.append(0.0)  # (urdfdom's default)
            continue
        value = _check_number(problems, inertia, name, owner)
        if value is None:
            return  # not finite: named already
        values.append(value)
    ixx, ixy, ixz, iyy, iyz, izz = values
    moments = np.linalg.eigvalsh(np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))
    tol = max(INERTIA_TOL * abs(moments).max(), INERTIA_FLOOR)
    if moments[0] < -tol:
        problems.append(f"{owner} has an inertia that is not positive semi-definite (principal "
                     f"moments {', '.join(f'{m:.3g}' for m in moments)} kg·m²)")
    elif moments[0] + moments[1] < moments[2] - tol:
        problems.append(f"{owner} has principal moments {', '.join(f'{m:.3g}' for m in moments)} "
                     "kg·m², which break the triangle inequality (I₁ + I₂ ≥ I₃): no rigid body "
                     "has that inertia")


def _link_of(joint: ET.Element, role: str) -> str:
    """The link a joint's ``<parent>`` or ``<child>`` names ('' where it names none)."""
    element = joint.find(role)
    return "" if element is None else element.get("link", "")


def validate_urdf(root: ET.Element, source: str) -> None:
    """Raise RobotLoadError naming what is wrong with the URDF ``root`` (read from ``source``)."""
    problems: list[str] = []
    links = root.findall("link")
    joints = root.findall("joint")
    link_names = [link.get("name", "") for link in links]
    joint_names = [joint.get("name", "") for joint in joints]
    for kind, names in (("link", link_names), ("joint", joint_names)):
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            problems.append(f"{kind} name(s) {', '.join(map(repr, repeated))} used more than once")
    for link in links:
        owner = f"link {link.get('name', '')!r}"
        _check_inertial(problems, link, owner)
        for kind in ("visual", "collision"):
            for element in link.findall(kind):
                _check_vector(problems, element.find("origin"), "xyz", f"{owner} {kind}")
                _check_vector(problems, element.find("origin"), "rpy", f"{owner} {kind}")
    parent_of: dict[str, str] = {}
    known = set(link_names)
    moving = 0
    for joint in joints:
        name, kind = joint.get("name", ""), joint.get("type", "")
        owner = f"joint {name!r}"
        if kind in UNSUPPORTED:
            problems.append(f"{owner} is {kind!r}: a floating base and planar joints are not "
                         "supported (the stack controls fixed-base arms)")
        moving += kind in MOVING
        _check_vector(problems, joint.find("origin"), "xyz", owner)
        _check_vector(problems, joint.find("origin"), "rpy", owner)
        _check_vector(problems, joint.find("axis"), "xyz", owner, nonzero=kind in MOVING)
        limit = joint.find("limit")
        for attribute in ("lower", "upper", "effort", "velocity"):
            _check_number(problems, limit, attribute, owner)
        parent, child = (_link_of(joint, role) for role in ("parent", "child"))
        for role, link in (("parent", parent), ("child", child)):
            if link not in known:
                problems.append(f"{owner} names {role} link {link!r}, which the URDF does not "
                                "define")
        if child in parent_of:
            problems.append(f"link {child!r} is moved by two joints ({parent_of[child]!r} and "
                         f"{name!r}): a kinematic loop, which a URDF cannot describe")
        else:
            parent_of[child] = name
    # a chain that closes on itself: following parents from any link must end at a root
    link_parent: dict[str, str] = {}
    for joint in joints:
        link_parent.setdefault(_link_of(joint, "child"), _link_of(joint, "parent"))
    for start in link_parent:
        seen, link = set(), start
        while link in link_parent and link not in seen:
            seen.add(link)
            link = link_parent[link]
        if link in seen:
            problems.append(f"the joints around link {start!r} form a closed chain (a kinematic "
                         "loop): a URDF describes a tree")
            break
    if joints and not moving and not any(j.get("type") in UNSUPPORTED for j in joints):
        problems.append("no joint moves (every joint is fixed): there is nothing to control")
    if not joints:
        problems.append("the URDF has no joint: there is nothing to control")
    if problems:
        shown = "; ".join(problems[:MAX_LISTED])
        more = f"; and {len(problems) - MAX_LISTED} more" if len(problems) > MAX_LISTED else ""
        raise RobotLoadError(f"URDF {source!r} is not a valid arm: {shown}{more}")
