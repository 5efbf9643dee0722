"""The named arms: where each URDF lives, its end effector, home posture and locked joints.

Shipped arms live in the project's ``urdf/`` folder (installed as ``stack/urdf`` in a wheel).
Arms with ``source="example-robot-data"`` come from the installed example-robot-data
distribution, located through its file list (``importlib.metadata``), never a fixed path.

What a run uses for an arm where the user gives nothing (its default references, start,
circle, sine and gains) is its :class:`ArmDefaults`.
"""

from __future__ import annotations

import functools
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stack.errors import RobotLoadError, UnknownRobot

ERD = "example-robot-data"
SOURCES = ("shipped", ERD)

@dataclass(frozen=True)
class ArmDefaults:
    """What a run uses for an arm where the user gives nothing (units in brackets).

    task_trajectory, joint_trajectory : the default reference of each space (names of the
        trajectory registry, :mod:`stack.trajectories.registry`).
    starts : ((trajectory name, q0 [rad] or ``"ref"``), ...): where a run of that reference
        starts (``"ref"``: on the reference); any other starts at home.
    circle_centre : ``"home"``: the ``circle`` passes through the home pose's end effector;
        ``"inside"``: it is centred :data:`INSIDE` × the arm's reach from its first joint,
        towards the home pose's end effector (well inside the workspace, whatever the home).
    circle_radius [m] (None: :data:`RADIUS_OF_REACH` × the reach), circle_normal (3,): its
        size, and the world plane it lies in for a 3-D task (normal to ``circle_normal``).
    sine_amplitude [rad] : the ``sine`` about home, one value for every joint or one per joint.
    joint_gains, task_gains, posture_gains : (kp [1/s²], kd [1/s]) of joint-space computed
        torque, of operational-space control and of the null-space posture of the task laws;
        None: the laws' own defaults.
    posture_target : what that posture pulls towards (a redundant arm's self-motion):
        ``"home"`` (the catalogued home, chosen away from singularities and limits) or
        ``"reference"`` (the reference's joints q_ref(t), v_ref(t): the IK solution inside the
        joint limits; :class:`~stack.controllers.posture.NullSpacePosture`).
    """

    task_trajectory: str = "circle"
    joint_trajectory: str = "sine"
    starts: tuple[tuple[str, tuple[float, ...] | str], ...] = ()
    circle_centre: str = "home"
    circle_radius: float | None = 0.1
    circle_normal: tuple[float, float, float] = (1.0, 0.0, 0.0)
    sine_amplitude: float | tuple[float, ...] = 0.3
    joint_gains: tuple[float, float] | None = None
    task_gains: tuple[float, float] | None = None
    posture_gains: tuple[float, float] | None = None
    posture_target: str = "home"

    def start(self, trajectory: str) -> np.ndarray | str | None:
        """q0 [rad] of a run of ``trajectory``, ``"ref"`` (on the reference) or None (home)."""
        if trajectory in ("waypoints", "optimal"):  # through the user's points: on the first
            return "ref"
        start = dict(self.starts).get(trajectory)
        return start if start is None or isinstance(start, str) else np.array(start)


INSIDE = 0.55  # the generic circle's centre, as a fraction of the reach from the first joint
RADIUS_OF_REACH = 0.2  # the generic circle's radius, as a fraction of the reach


def _gains(kp: float) -> tuple[float, float]:
    """(kp, kd) with kd = 2·sqrt(kp): critically damped e'' + kd·e' + kp·e = 0."""
    return float(kp), float(2.0 * np.sqrt(kp))


# An arm the catalogue does not know (a user's URDF, or any given by its path): the catalogued
# arms' acceleration-level gains (unit-free: ω = 10 rad/s, √10 rad/s for the posture), and a
# circle sized by its reach, well inside its workspace, started on the reference (its home may
# be the stretched, singular configuration q = 0), and a null-space posture that keeps the
# reference's joints (inside the limits), not that home: a fixed posture holds a light distal
# joint only by its small inertia, and it can wind past its limit (NullSpacePosture).
GENERIC = ArmDefaults(
    starts=(("circle", "ref"),),
    circle_centre="inside",
    circle_radius=None,
    joint_gains=_gains(100.0),
    task_gains=_gains(100.0),
    posture_gains=_gains(10.0),
    posture_target="reference",
)


@dataclass(frozen=True)
class ArmSpec:
    """A catalogued arm.

    Attributes
    ----------
    name : the catalogue name (``--robot NAME``).
    description : one line for ``--list-robots``.
    urdf : the URDF's path relative to the source's folder, resolved by :func:`urdf_path`:
        ``urdf/`` for ``source="shipped"``, ``share/example-robot-data/`` for
        ``source="example-robot-data"`` (e.g. ``robots/ur_description/urdf/ur5_robot.urdf``).
    ee_frame : the end-effector frame tracked by default.
    task : ``"planar"`` (2 in-plane coordinates) or ``"position"`` (3-D position).
    source : ``"shipped"`` or ``"example-robot-data"``.
    home : a configuration of the model after locking, away from singularities and limits
        [rad], or None for the middle of the limits.
    locked_joints : joints removed from the model with ``pin.buildReducedModel``, held at
        ``locked_values`` (one per locked joint; empty: 0).
    defaults : what a run uses for it where the user gives nothing.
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
    defaults: ArmDefaults = GENERIC


def shipped_urdf_dir() -> Path:
    """The folder of the shipped URDFs: ``stack/urdf`` in a wheel, ``urdf/`` in a checkout."""
    package = Path(__file__).resolve().parents[1]  # stack/
    for candidate in (package / "urdf", package.parent / "urdf"):
        if (candidate / "two_link.urdf").is_file():
            return candidate
    raise FileNotFoundError("the shipped urdf/ folder is missing from this installation")


def _erd_arm(
    name: str,
    description: str,
    urdf: str,
    ee_frame: str,
    home: tuple[float, ...],
    *,
    circle_radius: float,
    circle_normal: tuple[float, float, float],
    sine_amplitude: tuple[float, ...],
    joint_kp: float = 100.0,
    task_kp: float = 100.0,
    null_kp: float = 10.0,
    locked_joints: tuple[str, ...] = (),
    locked_values: tuple[float, ...] = (),
) -> ArmSpec:
    if len(sine_amplitude) != len(home):
        raise ValueError(f"{name}: one sine amplitude per joint")
    defaults = ArmDefaults(
        circle_radius=float(circle_radius),
        circle_normal=tuple(float(c) for c in circle_normal),
        sine_amplitude=tuple(float(a) for a in sine_amplitude),
        joint_gains=_gains(joint_kp),
        task_gains=_gains(task_kp),
        posture_gains=_gains(null_kp),
    )
    return ArmSpec(
        name,
        description,
        urdf,
        ee_frame=ee_frame,
        task="position",
        source=ERD,
        home=tuple(float(q) for q in home),
        locked_joints=locked_joints,
        locked_values=locked_values,
        defaults=defaults,
    )


_UR = "robots/ur_description/urdf/{}_robot.urdf"

# Homes checked by tests/test_catalogue.py: every joint ≥ 0.2 rad inside its limits, smallest
# singular value of the 3-D position Jacobian > 0.05 m/rad; the default circle (centred on the
# home end-effector position, in the world y–z plane: normal +x, facing the arm) is reachable
# by IK inside the limits with the singular value > 0.03 m/rad; home ± sine_amplitude stays
# ≥ 0.1 rad inside the limits. Gains: ω = 10 rad/s joint and task space, √10 rad/s null space.
# z1: its 'gripperStator' name is both a joint and a link (ambiguous for getFrameId), so the end
# effector is 'gripperMover', the gripper hinge 0.1 m past the last wrist joint.
ERD_ARMS: tuple[ArmSpec, ...] = (
    _erd_arm(
        "ur3",
        "Universal Robots UR3, 6-DOF (example-robot-data)",
        _UR.format("ur3"),
        "tool0",
        (0.0, -1.2, 1.6, -1.9, -1.57, 0.0),
        circle_radius=0.05,
        circle_normal=(1.0, 0.0, 0.0),
        sine_amplitude=(0.3,) * 6,
    ),
    _erd_arm(
        "ur5",
        "Universal Robots UR5, 6-DOF (example-robot-data)",
        _UR.format("ur5"),
        "tool0",
        (0.0, -1.2, 1.6, -1.9, -1.57, 0.0),
        circle_radius=0.1,
        circle_normal=(1.0, 0.0, 0.0),
        sine_amplitude=(0.3,) * 6,
    ),
    _erd_arm(
        "ur10",
        "Universal Robots UR10, 6-DOF (example-robot-data)",
        _UR.format("ur10"),
        "tool0",
        (0.0, -1.2, 1.6, -1.9, -1.57, 0.0),
        circle_radius=0.15,
        circle_normal=(1.0, 0.0, 0.0),
        sine_amplitude=(0.3,) * 6,
    ),
    _erd_arm(
        "panda",
        "Franka Emika Panda, 7-DOF, fingers locked (example-robot-data)",
        "robots/panda_description/urdf/panda.urdf",
        "panda_hand_tcp",
        (0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4),
        circle_radius=0.1,
        circle_normal=(1.0, 0.0, 0.0),
        sine_amplitude=(0.3,) * 7,
        locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
        locked_values=(0.02, 0.02),
    ),
    _erd_arm(
        "xarm7",
        "UFACTORY xArm7, 7-DOF (example-robot-data)",
        "robots/xarm_description/urdf/xarm7.urdf",
        "link_eef",
        (0.0, -0.3, 0.0, 1.0, 0.0, 1.3, 0.0),
        circle_radius=0.1,
        circle_normal=(1.0, 0.0, 0.0),
        sine_amplitude=(0.3,) * 7,
    ),
    _erd_arm(
        "z1",
        "Unitree Z1, 6-DOF, gripper locked (example-robot-data)",
        "robots/z1_description/urdf/z1.urdf",
        "gripperMover",
        (0.0, 1.2, -1.2, 0.0, 0.0, 0.0),
        circle_radius=0.08,
        circle_normal=(1.0, 0.0, 0.0),
        sine_amplitude=(0.2,) * 6,
        locked_joints=("jointGripper",),
        locked_values=(0.0,),
    ),
    _erd_arm(
        "so101",
        "SO-ARM101 (LeRobot), 5-DOF, gripper locked (example-robot-data)",
        "robots/so_arm_description/urdf/so101.urdf",
        "gripper_frame_link",
        (0.0, -0.5, 0.5, 0.5, 0.0),
        circle_radius=0.04,
        circle_normal=(1.0, 0.0, 0.0),
        sine_amplitude=(0.2,) * 5,
        locked_joints=("gripper",),
        locked_values=(0.0,),
    ),
)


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
            defaults=ArmDefaults(  # the report's references and starts (E10's, E6's)
                task_trajectory="report-circle",
                joint_trajectory="report-sine",
                starts=(
                    ("report-circle", (-np.pi / 4, np.pi / 3)),  # 0.49 m off the circle
                    ("report-sine", (0.0, np.pi / 12)),
                ),
            ),
        ),
        ArmSpec(
            "two_link_unit",
            "the report's kinematics arm: a1 = a2 = 1 m, point masses 0.1 kg",
            "two_link_unit.urdf",
            ee_frame="tip",
            task="planar",
            home=(np.pi / 4, np.pi / 2),
            defaults=ArmDefaults(task_trajectory="report-circle", joint_trajectory="report-sine"),
        ),
        *ERD_ARMS,
    )
}


def arm_spec(name: str) -> ArmSpec:
    """The catalogue entry called ``name``; raises UnknownRobot listing the valid names."""
    try:
        return ARMS[name]
    except KeyError:
        raise UnknownRobot(name, ARMS) from None


@functools.cache
def erd_share_dir() -> Path:
    """The ``share`` folder holding ``example-robot-data/``: the package directory of its URIs.

    Found from the installed distribution's file list, so it works for any install prefix.
    Raises RobotLoadError when example-robot-data is not installed.
    """
    try:
        dist = importlib.metadata.distribution(ERD)
    except importlib.metadata.PackageNotFoundError:
        raise RobotLoadError(
            f"the {ERD} arms need the {ERD} package, which is not installed: "
            f"python -m pip install {ERD}"
        ) from None
    for file in dist.files or ():
        parts = file.parts
        for i in range(len(parts) - 2):
            if parts[i : i + 3] == ("share", ERD, "robots"):
                share = Path(dist.locate_file(Path(*parts[: i + 1])))
                if (share / ERD / "robots").is_dir():
                    return share
    raise RobotLoadError(
        f"the installed {ERD} distribution (version {dist.version}) lists no "
        f"share/{ERD}/robots folder; reinstall it: python -m pip install --force-reinstall {ERD}"
    )


def urdf_path(spec: ArmSpec) -> Path:
    """Where the URDF of a catalogued arm is on this machine."""
    if spec.source == ERD:
        path = erd_share_dir() / ERD / spec.urdf
        if not path.is_file():
            raise RobotLoadError(
                f"arm {spec.name!r}: {ERD} has no {spec.urdf!r} (looked in {path.parent}); "
                f"this catalogue was written for {ERD} 6"
            )
        return path
    if spec.source != "shipped":
        raise RobotLoadError(
            f"arm {spec.name!r} has unknown source {spec.source!r}; valid: {', '.join(SOURCES)}"
        )
    return shipped_urdf_dir() / spec.urdf


def package_dirs(spec: ArmSpec) -> list[Path]:
    """Package directories for the ``package://`` URIs of a catalogued arm.

    For example-robot-data, ``package://example-robot-data/robots/...`` resolves in the
    ``share`` folder that holds ``example-robot-data/``.
    """
    if spec.source == ERD:
        return [erd_share_dir()]
    return []


def defaults(name: str) -> ArmDefaults:
    """The run defaults of catalogued arm ``name``; :data:`GENERIC` for any other (a path)."""
    spec = ARMS.get(name)
    return spec.defaults if spec is not None else GENERIC


def arm_dof(spec: ArmSpec) -> int:
    """Degrees of freedom after locking: the length of the home.

    Raises ValueError for an arm without one (every catalogued arm has a home).
    """
    if spec.home is None:
        raise ValueError(f"arm {spec.name!r} has no home, so its DOF is not in the catalogue")
    return len(spec.home)


def list_arms() -> list[tuple[str, int, str, str]]:
    """(name, DOF after locking, end-effector frame, description) of every catalogued arm.

    Reads the catalogue only (no model is loaded); the tests check the DOF against the models.
    """
    return [(s.name, arm_dof(s), s.ee_frame, s.description) for s in ARMS.values()]
