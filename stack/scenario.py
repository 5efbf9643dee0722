"""A run described as data: arm, task, controller, reference, plant, integrator → a RunLog.

The command line, the presets and the sweeps all build a :class:`Scenario` and call
:func:`run`; a rule about defaults lives here once.

Defaults (``--space task``): the report's circle μ_d = [0.4 + 0.3 sin 0.2t, 0.4 − 0.3 cos 0.2t]
[m] tracked by operational-space control (task-space computed torque) with the report's gains
Kp = Kd = 4, from q0 = [−π/4, π/3] rad (E10's start, 0.49 m off the circle), g = 9.81 m/s²,
dt = 0.01 s, 30 s, RK4. ``--space joint``: the report's joint sine with computed torque,
Kp = Kd = 4, from q0 = [0, π/12] rad (E6's start). Other arms: a circle through the home
pose's end-effector position and a sine about home (see :func:`default_trajectory`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from stack import catalogue
from stack._checks import as_vector
from stack.controllers.base import BACKENDS
from stack.controllers.integral import WithIntegral
from stack.controllers.registry import law, make_controller, why_no_kernel
from stack.controllers.task import TaskController
from stack.errors import InvalidArgument, UnknownName, UnknownRobot
from stack.kinematics import TwoLinkGeometry
from stack.log import RunLog
from stack.reference import sample_reference
from stack.robot import Robot, load_robot
from stack.sim import Friction, Mismatch, Plant, simulate, time_grid
from stack.task_space import TaskSpace
from stack.trajectories import (
    Circle,
    Cubic,
    FixedOrientation,
    Line,
    MinimumJerk,
    Sine,
    report_circle,
    report_joint_sine,
)

SPACES = ("joint", "task")
DEFAULT_CONTROLLER = {"joint": "computed-torque", "task": "operational-space"}

# trajectory name → (space, parameters with their defaults (None: derived from the arm))
TRAJECTORIES: dict[str, tuple[str, dict]] = {
    "report-sine": ("joint", {}),
    "sine": ("joint", {"amplitude": None, "omega": 0.5, "offset": None}),
    "cubic": ("joint", {"start": None, "goal": None, "tf": 8.0}),
    "min-jerk": ("joint", {"start": None, "goal": None, "tf": 8.0}),
    "report-cubic": ("joint", {}),
    "report-circle": ("task", {}),
    "circle": ("task", {"centre": None, "radius": None, "omega": 0.2, "normal": None}),
    "line": ("task", {"start": None, "goal": None, "tf": 8.0}),
}
TRAJECTORY_HELP = {
    "report-sine": "the report's q_d = [π/2 sin 0.2t, π/3 − π/4 cos 0.5t] [rad]",
    "sine": "q_d = offset + amplitude·sin(omega t) [rad, rad/s]; offset = home by default",
    "cubic": "cubic from start (default home) to goal [rad] in tf [s], zero end velocities",
    "min-jerk": "minimum-jerk from start (default home) to goal [rad] in tf [s]",
    "report-cubic": "the report's kinematic reference: cubic from IK(1, 1) to IK(−1, 1.5), 8 s",
    "report-circle": "the report's μ_d = [0.4 + 0.3 sin 0.2t, 0.4 − 0.3 cos 0.2t] [m]",
    "circle": "circle of radius [m] about centre [m] at omega [rad/s] in the plane normal to "
    "normal; default: through the home pose's end effector",
    "line": "straight line from start (default: home's end effector) to goal [m] in tf [s], "
    "minimum-jerk timing",
}


@dataclass
class Scenario:
    """Everything a run needs; ``None`` means the default for the arm and space."""

    robot: str = "two_link"
    package_dirs: tuple = ()
    ee: str | None = None
    lock: tuple = ()
    task: str | None = None  # task kind: "planar", "position" or "pose"; None: the arm's
    space: str = "task"
    controller: str | None = None  # a registered name, or a user's "file.py:Class"
    backend: str = "auto"  # where the law runs: "auto", "compiled" or "python"
    trajectory: str | None = None
    params: dict = field(default_factory=dict)
    kp: object = None
    kd: object = None
    ki: object = None
    anti_windup: str | None = None
    q0: object = None  # list [rad], "ref" (the reference at t = 0) or None (the default)
    v0: object = None  # list [rad/s], "ref" or None (zero)
    q0_offset: object = 0.0  # added to q0 [rad]
    duration: float = 30.0
    dt: float = 0.01
    integrator: str = "rk4"
    gravity: bool = True
    friction: tuple = (0.0, 0.0)  # viscous b [N·m·s/rad], Coulomb c [N·m]
    torque_limit: object = "urdf"  # "urdf", "none" or numbers [N·m]
    mass_scale: object = 1.0
    payload: float = 0.0
    position_limits: bool = False
    elbow: int | None = None  # 2-link IK elbow for task references: +1 (default) or −1
    seed: int = 0
    preset: str | None = None

    def replace(self, **changes) -> Scenario:
        return dataclasses.replace(self, **changes)


@dataclass
class Setup:
    """The built pieces of a scenario, before running it."""

    scenario: Scenario
    robot: Robot
    task: TaskSpace | None
    controller: object
    plant: Plant
    reference: object
    t: np.ndarray
    q0: np.ndarray
    v0: np.ndarray
    trajectory: object
    settings: dict


def _arm_extra(robot_name: str) -> dict:
    try:
        return catalogue.arm_spec(robot_name).extra
    except UnknownRobot:
        return {}


def default_trajectory(name: str, robot: Robot, task: TaskSpace | None, params: dict):
    """Build trajectory ``name`` with ``params`` (unknown parameters raise)."""
    if name not in TRAJECTORIES:
        raise UnknownName("trajectory", name, TRAJECTORIES)
    space, defaults = TRAJECTORIES[name]
    unknown = sorted(set(params) - set(defaults))
    if unknown:
        valid = ", ".join(defaults) or "none"
        raise InvalidArgument(
            f"trajectory {name!r} has no parameter {', '.join(unknown)}; its parameters: {valid}"
        )
    p = {**defaults, **params}
    for key in ("omega", "tf", "radius"):
        if key in p and p[key] is not None:
            p[key] = _param_scalar(name, key, p[key])
    extra = _arm_extra(robot.name)
    home = robot.home
    if name == "report-sine":
        return report_joint_sine()
    if name == "report-circle":
        return report_circle()
    if name == "report-cubic":
        geometry = TwoLinkGeometry.from_task(task or TaskSpace(robot))
        q_start, q_goal = geometry.ik([1.0, 1.0]), geometry.ik([-1.0, 1.5])
        zero = np.zeros(2)
        return Cubic(q_start, zero, q_goal, zero, 8.0)
    if name == "sine":
        nv = robot.nv
        amplitude = (
            p["amplitude"] if p["amplitude"] is not None else extra.get("sine_amplitude", 0.3)
        )
        amplitude = _param_per_joint(name, "amplitude", amplitude, nv)
        offset = home if p["offset"] is None else as_vector("offset", p["offset"], robot.nq)
        omega = np.full(nv, p["omega"])
        return Sine(offset, amplitude, omega, np.zeros(nv))
    if name in ("cubic", "min-jerk"):
        start = home if p["start"] is None else as_vector("start", p["start"], robot.nq)
        if p["goal"] is None:
            raise InvalidArgument(f"trajectory {name!r} needs a goal (--param goal=...) [rad]")
        goal = as_vector("goal", p["goal"], robot.nq)
        if name == "cubic":
            return Cubic(start, np.zeros(robot.nv), goal, np.zeros(robot.nv), p["tf"])
        return MinimumJerk(start, goal, p["tf"])
    task = task or TaskSpace(robot)
    x_home = task.x(home)
    if task.kind == "pose":  # the position moves, the orientation stays the home pose's
        position_task = TaskSpace(robot, "position", task.frame)
        path = default_trajectory(name, robot, position_task, params)
        return FixedOrientation(path, pin.exp3(x_home[3:]))
    if name == "line":
        start = x_home if p["start"] is None else task.check_x(p["start"], "start")
        if p["goal"] is None:
            raise InvalidArgument("trajectory 'line' needs a goal (--param goal=...) [m]")
        return Line(start, task.check_x(p["goal"], "goal"), p["tf"])
    # circle: through x(home) at t = 0 unless a centre is given
    radius = p["radius"] if p["radius"] is not None else extra.get("circle_radius", 0.1)
    if task.m == 2:
        if p["normal"] is not None:
            raise InvalidArgument("a planar arm's circle lies in its plane: drop --param normal")
        u, w = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    else:
        normal = as_vector(
            "circle normal",
            p["normal"] if p["normal"] is not None else extra.get("circle_normal", (1.0, 0.0, 0.0)),
            3,
        )
        if np.linalg.norm(normal) < 1e-9:
            raise InvalidArgument("circle normal must be a non-zero 3-vector")
        normal = normal / np.linalg.norm(normal)
        u = np.cross(normal, [0.0, 0.0, 1.0])
        u = u if np.linalg.norm(u) > 1e-6 else np.cross(normal, [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(normal, u)
    centre = x_home - radius * u if p["centre"] is None else task.check_x(p["centre"], "centre")
    return Circle(centre, radius, p["omega"], u, w)


def _param_scalar(trajectory: str, key: str, value) -> float:
    if isinstance(value, (list, tuple, np.ndarray)) or isinstance(value, str):
        raise InvalidArgument(f"trajectory {trajectory!r}: {key} takes one number, got {value!r}")
    return float(value)


def _param_per_joint(trajectory: str, key: str, value, nv: int) -> np.ndarray:
    values = np.atleast_1d(np.asarray(value, dtype=float))
    if values.shape == (1,):
        return np.full(nv, values[0])
    return as_vector(f"trajectory {trajectory!r}: {key}", values, nv)


# the catalogue's per-arm gains are tuned for these laws (acceleration-level, so unit-free)
ARM_GAINS = {"computed-torque": "joint", "operational-space": "task"}


def _default_gains(scenario: Scenario, robot: Robot, controller: str) -> dict:
    """The scenario's gains; where it gives none, the arm's tuned ones for the default laws."""
    gains = {k: getattr(scenario, k) for k in ("kp", "kd", "ki")}
    space = ARM_GAINS.get(controller)
    if space is not None:
        extra = _arm_extra(robot.name)
        for key in ("kp", "kd"):
            if gains[key] is None and f"{space}_{key}" in extra:
                gains[key] = extra[f"{space}_{key}"]
    return gains


def build(scenario: Scenario) -> Setup:
    """Load the arm and build the task space, controller, plant, reference and initial state."""
    s = scenario
    if s.space not in SPACES:
        raise InvalidArgument(f"unknown space {s.space!r}; valid spaces: joint, task")
    robot = load_robot(
        s.robot,
        package_dirs=list(s.package_dirs),
        ee_frame=s.ee,
        gravity=s.gravity,
        locked_joints=list(s.lock),
    )
    if s.backend not in BACKENDS:
        raise InvalidArgument(
            f"unknown backend {s.backend!r}; valid backends: {', '.join(BACKENDS)}"
        )
    controller_name = s.controller or DEFAULT_CONTROLLER[s.space]
    spec = law(controller_name)
    cls = spec.cls
    trajectory_name = s.trajectory or _default_trajectory_name(robot, s.space)
    traj_space = TRAJECTORIES.get(trajectory_name, (s.space,))[0]
    uses_task = cls.space == "task" or traj_space == "task" or s.space == "task"
    task = TaskSpace(robot, s.task) if uses_task or s.task else None
    trajectory = default_trajectory(trajectory_name, robot, task, dict(s.params))
    t = time_grid(s.duration, s.dt)
    if s.elbow is not None and traj_space != "task":
        raise InvalidArgument(
            f"--elbow chooses the IK branch of a task trajectory; {trajectory_name!r} is a "
            "joint one"
        )
    if cls.command == "velocity":
        _refuse_plant_options(s, controller_name)
    reference = sample_reference(
        t, trajectory, traj_space, robot, task, elbow=s.elbow or 1, seed=s.seed
    )
    options = {}
    if s.anti_windup not in (None, "none"):
        if not issubclass(cls, WithIntegral) or cls.command != "torque":
            raise InvalidArgument(
                f"controller {controller_name!r} has no integral: anti-windup applies to "
                "pid-gravity and task-pid-gravity"
            )
        options["anti_windup"] = s.anti_windup
    plant = Plant(
        robot,
        friction=Friction.make(robot.nv, *s.friction),
        torque_limit=s.torque_limit,
        mismatch=Mismatch(s.mass_scale, s.payload),
        position_limits=s.position_limits,
    )
    if options.get("anti_windup"):
        if plant.torque_limit is None or not np.any(np.isfinite(plant.torque_limit)):
            raise InvalidArgument(
                f"anti-windup {s.anti_windup!r} works against the torque limits, and this run "
                "has none: give --torque-limit urdf or numbers [N·m]"
            )
        options["torque_limit"] = plant.torque_limit
    extra = _arm_extra(robot.name)
    if issubclass(cls, TaskController) and "null_kp" in extra:  # the arm's posture gains
        options.update(kp_posture=extra["null_kp"], kd_posture=extra.get("null_kd"))
    controller = make_controller(
        spec, robot, task, **_default_gains(s, robot, controller_name), backend=s.backend,
        **options,
    )
    q0 = _initial(
        s.q0, reference.q[0], _default_q0(robot, s.space, trajectory_name), robot.nq, "q0"
    )
    offset = np.atleast_1d(np.asarray(s.q0_offset, dtype=float))
    q0 = q0 + (offset[0] if offset.shape == (1,) else as_vector("q0_offset", offset, robot.nq))
    v0 = _initial(s.v0, reference.v[0], np.zeros(robot.nv), robot.nv, "v0")
    settings = {
        "robot": robot.name,
        "ee_frame": robot.ee_frame,
        "space": s.space,
        "task_kind": task.kind if task else None,
        "task_frame": task.frame if task else None,
        "controller": controller_name,
        "controller_repr": repr(controller),
        "controller_source": _law_source(spec),
        "backend": controller.backend,
        "backend_note": None if controller.kernel is not None else why_no_kernel(spec, controller),
        "gains": controller.gains,
        "anti_windup": s.anti_windup,
        "trajectory": trajectory_name,
        "trajectory_params": dict(s.params),
        "gravity": s.gravity,
        "duration": s.duration,
        "friction": {"b": list(plant.friction.b), "c": list(plant.friction.c)},
        "torque_limit": None if plant.torque_limit is None else plant.torque_limit.tolist(),
        "mismatch": {"mass_scale": s.mass_scale, "payload": s.payload},
        "initial_state": {"q0": q0.tolist(), "v0": v0.tolist()},
        "seed": s.seed,
        "preset": s.preset,
    }
    return Setup(s, robot, task, controller, plant, reference, t, q0, v0, trajectory, settings)


def run(scenario: Scenario, progress=None) -> tuple[RunLog, Setup]:
    """Build and simulate ``scenario``; the log's ``settings`` record every choice."""
    setup = build(scenario)
    log = simulate(
        setup.controller,
        setup.plant,
        setup.reference,
        setup.t,
        setup.q0,
        setup.v0,
        integrator=scenario.integrator,
        task=setup.task,
        settings=setup.settings,
        progress=progress,
    )
    return log, setup


def _law_source(spec) -> dict | None:
    """Where a user's law came from (its file and the file's SHA-256), for the run's record."""
    if spec.plugin is None:
        return None
    import hashlib
    import inspect

    try:
        path = inspect.getsourcefile(spec.cls)
    except TypeError:
        path = None
    out = {"spec": spec.plugin, "class": spec.cls.__qualname__, "file": path}
    if path:
        with open(path, "rb") as f:
            out["sha256"] = hashlib.sha256(f.read()).hexdigest()
    return out


def _refuse_plant_options(s: Scenario, controller: str) -> None:
    """A kinematic law drives the joint velocities directly: plant options would be ignored."""
    given = []
    if any(np.any(np.asarray(f, dtype=float) != 0) for f in s.friction):
        given.append("friction")
    if np.any(np.asarray(s.mass_scale, dtype=float) != 1.0) or s.payload != 0.0:
        given.append("mismatch")
    if not (isinstance(s.torque_limit, str) and s.torque_limit in ("urdf", "none")):
        given.append("torque limit")
    if s.v0 is not None:
        given.append("v0")
    if s.position_limits:
        given.append("position limits")
    if given:
        raise InvalidArgument(
            f"controller {controller!r} commands joint velocities (a kinematic plant, no "
            f"dynamics): {', '.join(given)} would have no effect; drop them or pick a torque law"
        )


def _default_trajectory_name(robot: Robot, space: str) -> str:
    if robot.name in ("two_link", "two_link_unit") and robot.task_kind == "planar":
        return "report-circle" if space == "task" else "report-sine"
    return "circle" if space == "task" else "sine"


def _default_q0(robot: Robot, space: str, trajectory: str) -> np.ndarray:
    if robot.name == "two_link":
        if trajectory == "report-circle":
            return np.array([-np.pi / 4, np.pi / 3])  # E10's start, off the circle
        if trajectory == "report-sine":
            return np.array([0.0, np.pi / 12])  # E6's start
    return robot.home.copy()


def _initial(value, ref_value, default, size, name):
    if value is None:
        return np.array(default, dtype=float)
    if isinstance(value, str):
        if value != "ref":
            raise InvalidArgument(f"{name} must be numbers or 'ref' (the reference at t = 0)")
        return np.array(ref_value, dtype=float)
    return as_vector(name, value, size).copy()
