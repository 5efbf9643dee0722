"""The named arms: where each URDF lives, its end effector, home posture and locked joints.

Shipped arms live in the project's ``urdf/`` folder (installed as ``stack/urdf`` in a wheel).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stack.errors import UnknownRobot


@dataclass(frozen=True)
class ArmSpec:
    """A catalogued arm.

    Attributes
    ----------
    name : the catalogue name (``--robot NAME``).
    urdf : path of the URDF, or a callable's result resolved by :func:`urdf_path`.
    ee_frame : the end-effector frame tracked by default.
    task : ``"planar"`` (2 in-plane coordinates) or ``"position"`` (3-D position).
    home : a configuration away from singularities and limits [rad], or None for q = 0.
    locked_joints : joints removed from the model (held at their ``home_locked`` value).
    """

    name: str
    description: str
    urdf: str
    ee_frame: str
    task: str
    source: str = "shipped"
    home: tuple[float, ...] | None = None
    locked_joints: tuple[str, ...] = ()
    locked_values: tuple[float, ...] = ()
    extra: dict = field(default_factory=dict)


def shipped_urdf_dir() -> Path:
    """The folder of the shipped URDFs: ``stack/urdf`` in a wheel, ``urdf/`` in a checkout."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "urdf", here.parent / "urdf"):
        if (candidate / "two_link.urdf").is_file():
            return candidate
    raise FileNotFoundError("the shipped urdf/ folder is missing from this installation")


ARMS: dict[str, ArmSpec] = {
    spec.name: spec
    for spec in (
        ArmSpec(
            "two_link",
            "the report's dynamics arm: a1 = 0.5 m, a2 = 0.4 m, point masses 2 kg and 1 kg",
            "two_link.urdf",
            ee_frame="tip",
            task="planar",
            home=(-np.pi / 4, np.pi / 3),
        ),
        ArmSpec(
            "two_link_unit",
            "the report's kinematics arm: a1 = a2 = 1 m, point masses 0.1 kg",
            "two_link_unit.urdf",
            ee_frame="tip",
            task="planar",
            home=(np.pi / 4, np.pi / 2),
        ),
    )
}


def arm_spec(name: str) -> ArmSpec:
    """The catalogue entry called ``name``; raises UnknownRobot listing the valid names."""
    try:
        return ARMS[name]
    except KeyError:
        raise UnknownRobot(name, ARMS) from None


def urdf_path(spec: ArmSpec) -> Path:
    """Where the URDF of a catalogued arm is on this machine."""
    return shipped_urdf_dir() / spec.urdf


def package_dirs(spec: ArmSpec) -> list[Path]:
    """Package directories for the ``package://`` URIs of a catalogued arm."""
    return []
