"""The registry of named references (``--trajectory NAME --param KEY=VALUE``): one row each.

A row (:class:`TrajectorySpec`) says the space the reference lives in, its parameters with
their defaults (None: taken from the arm, :class:`~stack.model.catalogue.ArmDefaults`, or from its
home pose), one line of help, and how it is built. :func:`build_trajectory` checks the
parameters and builds it for an arm; a task reference on a pose task moves the position and
keeps the home pose's orientation.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from stack._checks import as_vector
from stack.errors import InvalidArgument, UnknownName
from stack.kinematics import TwoLinkGeometry, reach
from stack.model.catalogue import GENERIC, INSIDE, RADIUS_OF_REACH, ArmDefaults
from stack.model.robot import Robot
from stack.reference import SPACES
from stack.task_space import TaskSpace
from stack.trajectories.base import Trajectory
from stack.trajectories.joint import Cubic, MinimumJerk, Sine, report_joint_sine
from stack.trajectories.task import Circle, FixedOrientation, Line, report_circle

__all__ = ["SPACES", "TRAJECTORIES", "TrajectorySpec", "build_trajectory", "trajectory_spec"]
# parameters that take one number
_SCALARS = ("omega", "tf", "radius", "margin", "time_weight", "knots")
_PER_JOINT = {"sine": ("omega",)}  # except these, one number or one per joint


class Arm(NamedTuple):
    """What a builder reads of the arm: the robot, its task space (task references, or None),
    its run defaults and the run's joint limits (a reference timed under them; None: the
    URDF's)."""

    robot: Robot
    task: TaskSpace | None
    defaults: ArmDefaults
    limits: object = None


@dataclass(frozen=True)
class TrajectorySpec:
    """One named reference: ``build(arm, params)`` with every parameter present."""

    name: str
    space: str
    params: dict
    help: str
    build: Callable[[Arm, dict], Trajectory]


def _report_cubic(arm: Arm, p: dict) -> Trajectory:
    geometry = TwoLinkGeometry.from_task(arm.task or TaskSpace(arm.robot))
    zero = np.zeros(2)
    return Cubic(geometry.ik([1.0, 1.0]), zero, geometry.ik([-1.0, 1.5]), zero, 8.0)


def _home_angles(robot: Robot) -> np.ndarray:
    """Home as joint angles [rad]: the coordinates joint references are written in (the
    configuration itself where nq = nv; about the neutral one for continuous joints)."""
    return pin.difference(robot.model, pin.neutral(robot.model), robot.home)


def _sine(arm: Arm, p: dict) -> Trajectory:
    robot, nv = arm.robot, arm.robot.nv
    amplitude = arm.defaults.sine_amplitude if p["amplitude"] is None else p["amplitude"]
    amplitude = _per_joint("sine", "amplitude", amplitude, nv)
    offset = _home_angles(robot) if p["offset"] is None else as_vector("offset", p["offset"], nv)
    omega = _per_joint("sine", "omega", p["omega"], nv)
    return Sine(offset, amplitude, omega, np.zeros(nv))


TIMINGS = ("toppra", "ruckig", "fixed")


def _joint_points(arm: Arm, p: dict, name: str):
    """The run's limits and the waypoints of ``p`` as joint values [rad] inside them (task
    waypoints [m] by IK along the path)."""
    from stack.model.limits import JointLimits
    from stack.trajectories.waypoints import check_waypoints, joint_waypoints

    robot = arm.robot
    limits = arm.limits if arm.limits is not None else JointLimits.of(robot)
    if p["points"] is None:
        raise InvalidArgument(f"trajectory {name!r} needs --waypoints \"q1;q2;…\" (or a CSV "
                              "file), each waypoint nv joint values [rad]")
    if p["space"] not in SPACES:
        raise InvalidArgument(f"waypoints space {p['space']!r}; valid: {', '.join(SPACES)}")
    points = p["points"]
    if p["space"] == "task":  # task coordinates [m]: a joint path by IK along them
        points = joint_waypoints(arm.task or TaskSpace(robot), points)
    return limits, check_waypoints(points, robot.nv, limits.q_min, limits.q_max)


def _waypoints(arm: Arm, p: dict) -> Trajectory:
    from stack.trajectories.waypoints import FixedTimeSpline, ToppraTrajectory

    robot = arm.robot
    limits, w = _joint_points(arm, p, "waypoints")
    if p["timing"] not in TIMINGS:
        raise InvalidArgument(f"unknown timing {p['timing']!r}; valid timings: "
                              f"{', '.join(TIMINGS)}")
    if p["timing"] == "fixed":
        if p["tf"] is None:
            raise InvalidArgument("--timing fixed needs the path's duration: --duration T or "
                                  "--param tf=T [s]")
        return FixedTimeSpline(w, p["tf"])
    if p["tf"] is not None:
        raise InvalidArgument("--timing toppra finds the duration itself: drop --param tf, "
                              "or give --timing fixed")
    if p["timing"] == "ruckig":
        from stack.model.limits import MAX_ACCELERATION
        from stack.trajectories.online import JERK, RuckigTrajectory

        if not np.all(np.isfinite(limits.v_max)):
            raise InvalidArgument("--timing ruckig needs finite velocity limits: give "
                                  "--velocity-limit values [rad/s]")
        amax = MAX_ACCELERATION if p["amax"] is None else p["amax"]
        jmax = JERK if p["jmax"] is None else p["jmax"]
        return RuckigTrajectory(w[0], w[1:], limits.v_max,
                                _per_joint("waypoints", "amax", amax, robot.nv),
                                _per_joint("waypoints", "jmax", jmax, robot.nv))
    margin = _scalar("waypoints", "margin", p["margin"])
    a_max = None if p["amax"] is None else _per_joint("waypoints", "amax", p["amax"], robot.nv)
    return ToppraTrajectory(robot.model, w, limits.v_max, limits.tau_max, a_max, margin)


def _optimal(arm: Arm, p: dict) -> Trajectory:
    from stack.trajectories.optimal import OptimalTrajectory

    limits, w = _joint_points(arm, p, "optimal")  # (margin, time_weight, knots: numbers)
    return OptimalTrajectory(arm.robot.model, w, limits, p["margin"], p["time_weight"],
                             p["tf"], p["knots"])


def _start_goal(arm: Arm, p: dict, name: str) -> tuple[np.ndarray, np.ndarray]:
    robot, nv = arm.robot, arm.robot.nv
    start = _home_angles(robot) if p["start"] is None else as_vector("start", p["start"], nv)
    if p["goal"] is None:
        raise InvalidArgument(f"trajectory {name!r} needs a goal (--param goal=...) [rad]")
    return start, as_vector("goal", p["goal"], nv)


def _cubic(arm: Arm, p: dict) -> Trajectory:
    start, goal = _start_goal(arm, p, "cubic")
    zero = np.zeros(arm.robot.nv)
    return Cubic(start, zero, goal, zero, p["tf"])


def _min_jerk(arm: Arm, p: dict) -> Trajectory:
    return MinimumJerk(*_start_goal(arm, p, "min-jerk"), p["tf"])


def _line(arm: Arm, p: dict) -> Trajectory:
    task = arm.task
    start = task.x(arm.robot.home) if p["start"] is None else task.check_x(p["start"], "start")
    if p["goal"] is None:
        raise InvalidArgument("trajectory 'line' needs a goal (--param goal=...) [m]")
    return Line(start, task.check_x(p["goal"], "goal"), p["tf"])


def _circle(arm: Arm, p: dict) -> Trajectory:
    """Through x(home) at t = 0 (or well inside the workspace, as the arm's defaults say)
    unless a centre is given."""
    task, d = arm.task, arm.defaults
    base, length = reach(task)
    radius = d.circle_radius if p["radius"] is None else p["radius"]
    radius = RADIUS_OF_REACH * length if radius is None else radius
    if task.m == 2:
        if p["normal"] is not None:
            raise InvalidArgument("a planar arm's circle lies in its plane: drop --param normal")
        u, w = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    else:
        normal = as_vector("circle normal", d.circle_normal if p["normal"] is None
                           else p["normal"], 3)
        if np.linalg.norm(normal) < 1e-9:
            raise InvalidArgument("circle normal must be a non-zero 3-vector")
        normal = normal / np.linalg.norm(normal)
        u = np.cross(normal, [0.0, 0.0, 1.0])
        u = u if np.linalg.norm(u) > 1e-6 else np.cross(normal, [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(normal, u)
    x_home = task.x(arm.robot.home)
    if p["centre"] is not None:
        centre = task.check_x(p["centre"], "centre")
    elif d.circle_centre == "inside":
        towards = x_home - base
        towards = towards if np.linalg.norm(towards) > 1e-9 * length else u
        centre = base + INSIDE * length * towards / np.linalg.norm(towards)
    else:
        centre = x_home - radius * u
    return Circle(centre, radius, p["omega"], u, w)


def _rows(*specs: TrajectorySpec) -> dict[str, TrajectorySpec]:
    return {spec.name: spec for spec in specs}


TRAJECTORIES: dict[str, TrajectorySpec] = _rows(
    TrajectorySpec("report-sine", "joint", {},
                   "the report's q_d = [π/2 sin 0.2t, π/3 − π/4 cos 0.5t] [rad]",
                   lambda arm, p: report_joint_sine()),
    TrajectorySpec("sine", "joint", {"amplitude": None, "omega": 0.5, "offset": None},
                   "q_d = offset + amplitude·sin(omega t) [rad, rad/s], amplitude and omega "
                   "one value or one per joint; offset = home by default",
                   _sine),
    TrajectorySpec("cubic", "joint", {"start": None, "goal": None, "tf": 8.0},
                   "cubic from start (default home) to goal [rad] in tf [s], zero end velocities",
                   _cubic),
    TrajectorySpec("min-jerk", "joint", {"start": None, "goal": None, "tf": 8.0},
                   "minimum-jerk from start (default home) to goal [rad] in tf [s]", _min_jerk),
    TrajectorySpec("waypoints", "joint",
                   {"points": None, "timing": "toppra", "tf": None, "margin": 0.1, "amax": None,
                    "jmax": None, "space": "joint"},
                   "a C² spline through --waypoints, timed by toppra under the velocity, "
                   "torque (held back by --torque-margin) and optional acceleration (amax) "
                   "limits; or --timing ruckig: jerk-limited rest-to-rest segments (amax "
                   "default 10 rad/s², jmax 100 rad/s³); or --timing fixed in tf [s]",
                   _waypoints),
    TrajectorySpec("optimal", "joint",
                   {"points": None, "tf": None, "time_weight": 0.0, "margin": 0.1,
                    "knots": 50, "space": "joint"},
                   "through --waypoints, one optimal-control problem (crocoddyl Box-FDDP, "
                   "then mim-solvers CSQP) minimising ∫τᵀτ dt + time_weight·T [N²·m²] under "
                   "the torque (held back by --torque-margin), velocity and position "
                   "limits; T searched from toppra's time to 3× it, or fixed by tf [s]; "
                   "knots: the shooting intervals",
                   _optimal),
    TrajectorySpec("report-cubic", "joint", {},
                   "the report's kinematic reference: cubic from IK(1, 1) to IK(−1, 1.5), 8 s",
                   _report_cubic),
    TrajectorySpec("report-circle", "task", {},
                   "the report's μ_d = [0.4 + 0.3 sin 0.2t, 0.4 − 0.3 cos 0.2t] [m]",
                   lambda arm, p: report_circle()),
    TrajectorySpec("circle", "task",
                   {"centre": None, "radius": None, "omega": 0.2, "normal": None},
                   "circle of radius [m] about centre [m] at omega [rad/s] in the plane normal "
                   "to normal; default: through the home pose's end effector", _circle),
    TrajectorySpec("line", "task", {"start": None, "goal": None, "tf": 8.0},
                   "straight line from start (default: home's end effector) to goal [m] in tf "
                   "[s], minimum-jerk timing", _line),
)


def trajectory_spec(name: str) -> TrajectorySpec:
    """The row of reference ``name``; raises UnknownName listing the valid names."""
    try:
        return TRAJECTORIES[name]
    except KeyError:
        raise UnknownName("trajectory", name, TRAJECTORIES) from None


def build_trajectory(name: str, robot: Robot, task: TaskSpace | None, params: dict,
                     defaults: ArmDefaults = GENERIC, limits=None) -> Trajectory:
    """Build reference ``name`` for ``robot`` with ``params`` (unknown parameters raise)."""
    spec = trajectory_spec(name)
    unknown = sorted(set(params) - set(spec.params))
    if unknown:
        valid = ", ".join(spec.params) or "none"
        raise InvalidArgument(
            f"trajectory {name!r} has no parameter {', '.join(unknown)}; its parameters: {valid}"
        )
    p = {**spec.params, **params}
    for key in _SCALARS:
        if p.get(key) is not None and key not in _PER_JOINT.get(name, ()):
            p[key] = _scalar(name, key, p[key])
    if spec.space == "task":
        task = task or TaskSpace(robot)
        if task.kind == "pose":  # the position moves, the orientation stays the home pose's
            position = TaskSpace(robot, "position", task.frame)
            path = spec.build(Arm(robot, position, defaults), p)
            if path.dim != 3:  # the report's planar circle: its sampling names the mismatch
                return path
            return FixedOrientation(path, pin.exp3(task.x(robot.home)[3:]))
    return spec.build(Arm(robot, task, defaults, limits), p)


def _scalar(trajectory: str, key: str, value) -> float:
    if isinstance(value, (list, tuple, np.ndarray, str)):
        raise InvalidArgument(f"trajectory {trajectory!r}: {key} takes one number, got {value!r}")
    return float(value)


def _per_joint(trajectory: str, key: str, value, nv: int) -> np.ndarray:
    values = np.atleast_1d(np.asarray(value, dtype=float))
    if values.shape == (1,):
        return np.full(nv, values[0])
    return as_vector(f"trajectory {trajectory!r}: {key}", values, nv)
