"""The identified URDF: the arm's own URDF with identified inertials and ``<dynamics>`` tags.

Pinocchio gives each moving joint the inertia of its child link and of every link fixed to it
(fixed joints, and joints the robot locks), in the joint's frame, which is the child link's
frame. So the identified inertia of joint j goes into its child link's ``<inertial>`` (origin
at the centre of mass, axes the link's, inertia about the centre of mass), the links fixed to
it lose theirs (their mass is in it already), and each moving joint gets
``<dynamics damping="b" friction="c"/>``. A joint the robot locks becomes a fixed joint at its
locked value (its origin moved by the joint's motion there), so the file's model is the
robot's reduced model. Kinematics, visuals, collisions and mesh URIs are unchanged: the file
loads with the same ``--package-dir``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from stack.errors import InvalidArgument
from stack.output.atomic import write_text

__all__ = ["identified_urdf"]


def _f(x: float) -> str:
    return repr(float(x))


def _vec(values) -> str:
    return " ".join(_f(x) for x in values)


def _origin_of(joint: ET.Element) -> pin.SE3:
    origin = joint.find("origin")
    xyz = np.zeros(3) if origin is None else np.array(
        [float(x) for x in origin.get("xyz", "0 0 0").split()])
    rpy = np.zeros(3) if origin is None else np.array(
        [float(x) for x in origin.get("rpy", "0 0 0").split()])
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)


def _set_origin(joint: ET.Element, M: pin.SE3) -> None:
    origin = joint.find("origin")
    if origin is None:
        origin = ET.SubElement(joint, "origin")
    origin.set("xyz", _vec(M.translation))
    origin.set("rpy", _vec(pin.rpy.matrixToRpy(M.rotation)))


def _lock(joint: ET.Element, value: float) -> None:
    """Make ``joint`` fixed at ``value`` [rad or m]."""
    kind = joint.get("type")
    axis_el = joint.find("axis")
    axis = np.array([1.0, 0.0, 0.0]) if axis_el is None else np.array(
        [float(x) for x in axis_el.get("xyz", "1 0 0").split()])
    axis = axis / np.linalg.norm(axis)
    M = _origin_of(joint)
    if kind == "prismatic":
        motion = pin.SE3(np.eye(3), axis * value)
    elif kind in ("revolute", "continuous"):
        motion = pin.SE3(pin.exp3(axis * value), np.zeros(3))
    else:
        raise InvalidArgument(f"cannot lock joint {joint.get('name')!r} of type {kind!r}")
    _set_origin(joint, M * motion)
    joint.set("type", "fixed")
    for tag in ("axis", "limit", "dynamics", "mimic", "safety_controller", "calibration"):
        for el in joint.findall(tag):
            joint.remove(el)


def _set_inertial(link: ET.Element, inertia: pin.Inertia) -> None:
    for el in link.findall("inertial"):
        link.remove(el)
    inertial = ET.Element("inertial")
    ET.SubElement(inertial, "origin", xyz=_vec(inertia.lever), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=_f(inertia.mass))
    Ic = inertia.inertia
    ET.SubElement(inertial, "inertia", ixx=_f(Ic[0, 0]), ixy=_f(Ic[0, 1]), ixz=_f(Ic[0, 2]),
                  iyy=_f(Ic[1, 1]), iyz=_f(Ic[1, 2]), izz=_f(Ic[2, 2]))
    link.insert(0, inertial)


def identified_urdf(robot, inertias, b, c, path) -> Path:
    """Write the identified URDF of ``robot`` (inertias of joints 1..njoints−1, friction b, c
    per joint) to ``path``; returns the path."""
    root = ET.fromstring(robot.urdf_xml)
    joints = {j.get("name"): j for j in root.findall("joint")}
    links = {link.get("name"): link for link in root.findall("link")}
    children: dict[str, list[ET.Element]] = {}
    for j in joints.values():
        children.setdefault(j.find("parent").get("link"), []).append(j)
    model = robot.model
    moving = {model.names[j] for j in range(1, model.njoints)}
    for name, value in robot.locked.items():
        _lock(joints[name], value)
    for j in range(1, model.njoints):
        joint = joints.get(model.names[j])
        if joint is None:
            raise InvalidArgument(f"joint {model.names[j]!r} is not in the URDF")
        child = joint.find("child").get("link")
        _set_inertial(links[child], inertias[j - 1])
        stack = [child]
        while stack:  # the links fixed to the child lose their inertials
            for sub in children.get(stack.pop(), []):
                if sub.get("type") == "fixed" and sub.get("name") not in moving:
                    link = links[sub.find("child").get("link")]
                    for el in link.findall("inertial"):
                        link.remove(el)
                    stack.append(link.get("name"))
        for el in joint.findall("dynamics"):
            joint.remove(el)
        ET.SubElement(joint, "dynamics", damping=_f(b[j - 1]), friction=_f(c[j - 1]))
    ET.indent(root)
    text = '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    return write_text(Path(path), text)
