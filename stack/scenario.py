"""A run described as data: arm, task, controller, reference, plant, integrator → a RunLog.

The command line, the presets and the sweeps all build a :class:`Scenario` and call
:func:`run`; a rule about defaults lives here once.

Defaults (``--space task``): the report's circle μ_d = [0.4 + 0.3 sin 0.2t, 0.4 − 0.3 cos 0.2t]
[m] tracked by operational-space control (task-space computed torque) with the report's gains
Kp = Kd = 4, from q0 = [−π/4, π/3] rad (E10's start, 0.49 m off the circle), g = 9.81 m/s²,
dt = 0.01 s, 30 s, RK4. ``--space joint``: the report's joint sine with computed torque,
Kp = Kd = 4, from q0 = [0, π/12] rad (E6's start). Other arms: a circle through the home
pose's end-effector position and a sine about home, with the arm's tuned gains (each arm's
:class:`~stack.model.catalogue.ArmDefaults`; the references are
:mod:`stack.trajectories.registry`'s).
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass, field

import numpy as np

from stack._checks import as_vector
from stack.collision.distance import collision_of
from stack.controllers.avoidance import avoidance_options
from stack.controllers.integral import WithIntegral
from stack.controllers.learned import residual_options
from stack.controllers.mpc.options import scenario_options
from stack.controllers.plugin import run_users_law
from stack.controllers.registry import GAIN_FLAGS, LawSpec, law, make_controller, why_no_kernel
from stack.controllers.task import TaskController
from stack.errors import InvalidArgument
from stack.model import catalogue
from stack.model.catalogue import ArmDefaults
from stack.model.check import require_dynamics
from stack.model.controller_model import load_controller_model
from stack.model.limits import JointLimits
from stack.model.robot import Robot, load_robot
from stack.output.log import RunLog
from stack.reference import sample_reference
from stack.sim import Friction, JointEffects, Mismatch, Plant, simulate, time_grid
from stack.sim.footprint import check_run_fits
from stack.sim.runner import step_count
from stack.task_space import TaskSpace
from stack.trajectories.registry import SPACES, build_trajectory, trajectory_spec

DEFAULT_CONTROLLER = {"joint": "computed-torque", "task": "operational-space"}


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
    gamma: object = None  # the adaptive law's Γ: a number, "excitation[:RATE]" or None (default)
    projection: str | None = None  # the adaptive law's: "consistent", "none"; None: its default
    q0: object = None  # list [rad], "ref" (the reference at t = 0) or None (the default)
    v0: object = None  # list [rad/s], "ref" or None (zero)
    q0_offset: object = 0.0  # added to q0 [rad]
    duration: float = 30.0
    dt: float = 0.01
    integrator: str = "rk4"
    gravity: bool = True
    friction: object = (0.0, 0.0)  # viscous b [N·m·s/rad], Coulomb c [N·m]; or "urdf"
    # torque laws add the plant's friction model: False, True or "measured" (of the measured
    # velocity), "reference" (of the reference's: a feed-forward)
    compensate_friction: object = False
    implicit_friction: bool = False  # the plant's friction by a backward-Euler step
    joint_spring: object = None  # plant-only (K [N·m/rad], Q0 [rad]), scalars or per joint
    torque_ripple: object = None  # plant-only (A [N·m], N [1/rad]): A sin(N q)
    residual: str | None = None  # learned-computed-torque's: learn.py's folder, and where it
    residual_at: str | None = None  # evaluates r̂, "reference" or "measured" (None: reference)
    model_urdf: str | None = None  # the law's model from this URDF of the arm (None: the arm's)
    torque_limit: object = "urdf"  # "urdf", "none" or numbers [N·m]
    velocity_limit: object = "urdf"  # "urdf", "none" or numbers [rad/s]
    limit_scale: float = 1.0  # multiplies the URDF's effort and velocity limits [-]
    mass_scale: object = 1.0
    payload: float = 0.0
    position_limits: bool = False
    elbow: int | None = None  # 2-link IK elbow for task references: +1 (default) or −1
    seed: int = 0
    preset: str | None = None
    log_every: int = 1  # keep every N-th step in the log (and the last); metrics use every step
    # the mpc law's (None: its defaults, stack.controllers.mpc.options): knots, knot length [s],
    # solver, iterations per solve, control periods per solve, "qp" (the limit filter) or "none"
    horizon: int | None = None
    knot_dt: float | None = None
    mpc_solver: str | None = None
    mpc_iters: int | None = None
    mpc_every: int | None = None
    mpc_filter: str | None = None
    obstacles: tuple = ()  # collision checks (stack.collision), on when any of these is given
    scene: str | None = None
    safety_margin: float | None = None  # [m]; None: 0.01
    self_collision: bool = False

    def replace(self, **changes) -> Scenario:
        return dataclasses.replace(self, **changes)


@dataclass
class Setup:
    """The built pieces of a scenario, before running it."""

    scenario: Scenario
    robot: Robot
    task: TaskSpace | None
    controller: object
    law: LawSpec
    plant: Plant
    reference: object
    t: np.ndarray
    q0: np.ndarray
    v0: np.ndarray
    trajectory: object
    settings: dict


def _default_gains(scenario: Scenario, defaults: ArmDefaults, spec: LawSpec) -> dict:
    """The scenario's gains; where it gives none, the arm's tuned ones for the laws that take
    them (``LawSpec.tuned``: acceleration-level gains, so unit-free across arms)."""
    gains = {k: getattr(scenario, k) for k in GAIN_FLAGS}
    tuned = {"joint": defaults.joint_gains, "task": defaults.task_gains}.get(spec.tuned)
    if tuned is not None:
        for key, value in zip(("kp", "kd"), tuned):
            if gains[key] is None:
                gains[key] = value
    return gains


def build(scenario: Scenario) -> Setup:
    """Load the arm and build the task space, controller, plant, reference and initial state."""
    s = scenario
    if isinstance(s.log_every, bool) or not isinstance(s.log_every, int) or s.log_every < 1:
        raise InvalidArgument(f"--log-every takes a whole number ≥ 1, got {s.log_every!r}")
    if s.space not in SPACES:
        raise InvalidArgument(f"unknown space {s.space!r}; valid spaces: {', '.join(SPACES)}")
    robot = load_robot(
        s.robot,
        package_dirs=list(s.package_dirs),
        ee_frame=s.ee,
        gravity=s.gravity,
        locked_joints=list(s.lock),
    )
    controller_name = s.controller or DEFAULT_CONTROLLER[s.space]
    spec = law(controller_name)
    cls = spec.cls
    defaults = catalogue.defaults(s.robot)  # a path (a user's URDF): the generic ones
    trajectory_name = s.trajectory or (
        defaults.task_trajectory if s.space == "task" else defaults.joint_trajectory
    )
    traj_space = trajectory_spec(trajectory_name).space
    uses_task = cls.space == "task" or traj_space == "task" or s.space == "task"
    task = TaskSpace(robot, s.task) if uses_task or s.task else None
    plant = Plant(
        robot,
        friction=Friction.of(robot, s.friction),
        torque_limit=s.torque_limit,
        mismatch=Mismatch(s.mass_scale, s.payload),
        position_limits=s.position_limits,
        velocity_limit=s.velocity_limit,
        limit_scale=s.limit_scale,
        implicit_friction=s.implicit_friction,
        effects=JointEffects.make(robot.nv, s.joint_spring, s.torque_ripple),
    )
    plant.collision = collision_of(robot, s)  # (None: no collision checks)
    if s.implicit_friction:
        from stack.sim.integrators import step_of

        step_of(plant, s.integrator)  # refuses a scheme it does not combine with
    limits = plant.limits  # the run's limits: what a timed reference keeps, too
    trajectory = build_trajectory(trajectory_name, robot, task, dict(s.params), defaults,
                                  limits=limits)
    steps = step_count(s.duration, s.dt) + 1  # the memory the run needs, before it is taken
    check_run_fits(steps, robot.nq, robot.nv, task.m if task else 0, s.log_every)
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
    if options.get("anti_windup"):
        if plant.torque_limit is None or not np.any(np.isfinite(plant.torque_limit)):
            raise InvalidArgument(
                f"anti-windup {s.anti_windup!r} works against the torque limits, and this run "
                "has none: give --torque-limit urdf or numbers [N·m]"
            )
        options["torque_limit"] = plant.torque_limit
    if cls.uses_limits:  # (and the QP laws their own copy of the collision pairs)
        options.update(limits=plant.limits, **avoidance_options(spec, plant.collision))
    options.update(scenario_options(s, hasattr(cls, "set_preview"), controller_name, s.dt))
    options.update(residual_options(s, cls, controller_name))
    if cls.takes_posture and defaults.posture_gains is not None:
        options.update(zip(("kp_posture", "kd_posture"), defaults.posture_gains))
    if defaults.posture_target != "home" and _takes_posture_target(cls):
        options["posture_target"] = defaults.posture_target
    law_robot, law_task = load_controller_model(robot, task, s.model_urdf)
    controller = make_controller(
        spec, law_robot, law_task, **_default_gains(s, defaults, spec), backend=s.backend,
        **options,
    )
    if hasattr(controller, "set_preview"):  # a law that plans ahead reads the reference ahead
        controller.set_preview(t, reference)
    start = defaults.start(trajectory_name)
    if start is None or isinstance(start, str):  # home, or "ref": on the reference
        start = robot.home if start is None else reference.q[0]
    q0 = _initial(s.q0, reference.q[0], start, robot.nq, "q0")
    offset = np.atleast_1d(np.asarray(s.q0_offset, dtype=float))
    q0 = q0 + (offset[0] if offset.shape == (1,) else as_vector("q0_offset", offset, robot.nq))
    v0 = _initial(s.v0, reference.v[0], np.zeros(robot.nv), robot.nv, "v0")
    _require_inside(robot, plant.limits, q0)
    plant.collision and plant.collision.start_check(q0)  # a start in collision is refused
    if s.gamma is not None:
        if not hasattr(controller, "gamma"):
            raise InvalidArgument(
                f"--gamma is the adaptation gain of adaptive-computed-torque; controller "
                f"{controller_name!r} does not adapt"
            )
        from stack.controllers.adaptive import resolve_gamma

        controller.gamma = resolve_gamma(controller, s.gamma, reference)
    if s.projection is not None:
        if not hasattr(controller, "projection"):
            raise InvalidArgument(
                f"--projection keeps the estimate of adaptive-computed-torque plausible; "
                f"controller {controller_name!r} does not adapt"
            )
        controller.projection = s.projection
    if hasattr(controller, "true_parameters"):  # an adaptive law: what it should find
        from stack.controllers.adaptive import parameters_of

        controller.true_parameters = parameters_of(plant.model)
    if s.compensate_friction:
        if cls.command != "torque":
            raise InvalidArgument(
                f"--compensate-friction adds a torque; controller {controller_name!r} commands "
                "joint velocities: pick a torque law"
            )
        if cls.uses_limits:
            raise InvalidArgument(
                f"--compensate-friction with {controller_name!r}: the compensation would be "
                "added after the QP, outside its torque bounds, and the command could exceed "
                "its limit; pick a classic torque law"
            )
        controller.friction_compensation = plant.friction
        controller.friction_compensation_from = compensation_source(s.compensate_friction)
    if cls.command == "torque":  # the plant needs M(q) invertible (forward dynamics)
        require_dynamics(robot, q0)
    settings = {
        "robot": robot.name,
        "ee_frame": robot.ee_frame,
        "space": s.space,
        "task_kind": task.kind if task else None,
        "task_frame": task.frame if task else None,
        "controller": controller_name,
        "controller_repr": repr(controller),
        "controller_source": spec.source(), "model_urdf": s.model_urdf,
        "backend": controller.backend,
        # why a law with a kernel runs in Python (None: the kernel runs, or the law has none)
        "backend_note": (why_no_kernel(spec, controller)
                         if spec.kernel and controller.kernel is None else None),
        "gains": controller.gains,
        "posture_target": _posture_target(controller, cls, robot, task),
        "anti_windup": s.anti_windup,
        "gamma": s.gamma,
        "projection": getattr(controller, "projection", None),
        "trajectory": trajectory_name,
        "trajectory_params": dict(s.params),
        # a timed path's duration, peak ratios to the limits and solver status
        "trajectory_info": _trajectory_info(trajectory, robot, limits, reference, t),
        "gravity": s.gravity,
        "duration": s.duration,
        "friction": {"b": list(plant.friction.b), "c": list(plant.friction.c),
                     "source": "urdf" if s.friction == "urdf" else "given",
                     "compensated": (compensation_source(s.compensate_friction)
                                     if s.compensate_friction else False),
                     "integration": "implicit" if s.implicit_friction else "explicit"},
        "torque_limit": None if plant.torque_limit is None else plant.torque_limit.tolist(),
        "velocity_limit": plant.limits.v_max.tolist(),
        "limit_scale": s.limit_scale,
        "mismatch": {"mass_scale": s.mass_scale, "payload": s.payload}, **plant.effects.settings(),
        "residual": s.residual, "residual_at": getattr(controller, "residual_at", None),
        "initial_state": {"q0": q0.tolist(), "v0": v0.tolist()},
        "seed": s.seed,
        "preset": s.preset,
        "collision": plant.collision.settings() if plant.collision is not None else None,
    }
    return Setup(s, robot, task, controller, spec, plant, reference, t, q0, v0, trajectory,
                 settings)


def run(scenario: Scenario, progress=None) -> tuple[RunLog, Setup]:
    """Build and simulate ``scenario``; the log's ``settings`` record every choice."""
    setup = build(scenario)
    return simulate_setup(setup, progress), setup


def simulate_setup(setup: Setup, progress=None, journal=None) -> RunLog:
    """Simulate a built scenario (see :func:`build`); ``journal``: the runner's (its rows on
    disk as the run goes, :mod:`stack.output.journal`)."""
    scenario = setup.scenario
    return run_users_law(setup.law.plugin, setup.law.cls, lambda: simulate(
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
        log_every=scenario.log_every,
        journal=journal,
    ))


def law_inputs(scenario: Scenario) -> list[tuple]:
    """Every (t, q, v, ref) the law of ``scenario`` is called with along its closed-loop run
    (on the Python body): to replay the same states through another backend or law."""
    setup = build(scenario.replace(backend="python"))
    inputs, body = [], setup.controller.compute

    def recording(t, q, v, ref):
        inputs.append((t, q.copy(), v.copy(), ref))
        return body(t, q, v, ref)

    setup.controller.compute = recording
    simulate_setup(setup)
    return inputs


COMPENSATION_SOURCES = ("measured", "reference")


def compensation_source(value) -> str:
    """What --compensate-friction compensates from: True means "measured"."""
    if value is True:
        return "measured"
    if value in COMPENSATION_SOURCES:
        return value
    raise InvalidArgument(f"--compensate-friction {value!r}: give "
                          f"{' or '.join(COMPENSATION_SOURCES)} (bare: measured)")


def _refuse_plant_options(s: Scenario, controller: str) -> None:
    """A kinematic law drives the joint velocities directly: plant options would be ignored."""
    given = []
    if s.friction == "urdf" or any(np.any(np.asarray(f, dtype=float) != 0)
                                   for f in s.friction):
        given.append("friction")
    if np.any(np.asarray(s.mass_scale, dtype=float) != 1.0) or s.payload != 0.0:
        given.append("mismatch")
    if not (isinstance(s.torque_limit, str) and s.torque_limit in ("urdf", "none")):
        given.append("torque limit")
    if s.joint_spring is not None or s.torque_ripple is not None:
        given.append("joint spring / torque ripple")
    if s.v0 is not None:
        given.append("v0")
    if s.position_limits:
        given.append("position limits")
    if given:
        raise InvalidArgument(
            f"controller {controller!r} commands joint velocities (a kinematic plant, no "
            f"dynamics): {', '.join(given)} would have no effect; drop them or pick a torque law"
        )


def _trajectory_info(trajectory, robot: Robot, limits: JointLimits, reference, t
                     ) -> dict | None:
    """A timed path's record (``info``), with the peak ratios of its sampled reference to the
    limits where its timing did not measure them (fixed, ruckig)."""
    info = getattr(trajectory, "info", None)
    if info is None or "peak_ratios" in info:
        return info
    from stack.trajectories.waypoints import peak_ratios

    moving = t <= trajectory.duration  # (at rest on the last waypoint after it)
    return {**info, "peak_ratios": peak_ratios(robot.model, reference.q[moving],
                                               reference.v[moving], reference.a[moving],
                                               limits.v_max, limits.tau_max)}


def _posture_target(controller, cls, robot: Robot, task) -> str | None:
    """What a redundant arm's null-space posture pulls towards: "home" or "reference" (None:
    the law has no posture, or the arm no null space)."""
    posture = getattr(controller, "posture", None)
    if posture is not None:
        return posture.target
    redundant = task is not None and task.m < robot.nv
    return "home" if cls.takes_posture and redundant and cls.space == "task" else None


def _takes_posture_target(cls) -> bool:
    """Whether law ``cls`` takes ``posture_target``: the task laws (TaskController) and a
    user's subclass of one whose constructor still takes it (the QP laws' posture: home)."""
    if not (cls.takes_posture and issubclass(cls, TaskController)):
        return False
    params = inspect.signature(cls.__init__).parameters.values()
    return any(p.name == "posture_target" or p.kind is p.VAR_KEYWORD for p in params)


def _require_inside(robot: Robot, limits, q0: np.ndarray) -> None:
    """A start outside the joint position limits is refused, naming the joints."""
    if robot.nq != robot.nv:
        return
    outside, names = limits.outside(q0), robot.joint_names
    if len(outside):
        listed = "; ".join(
            f"{names[i]!r} at {q0[i]:.6g}, limits [{limits.q_min[i]:.6g}, {limits.q_max[i]:.6g}]"
            for i in outside[:5])
        raise InvalidArgument(f"the start q0 is outside the joint position limits [rad or m]: "
                              f"{listed}; give a --q0 inside them")


def _initial(value, ref_value, default, size, name):
    if value is None:
        return np.array(default, dtype=float)
    if isinstance(value, str):
        if value != "ref":
            raise InvalidArgument(f"{name} must be numbers or 'ref' (the reference at t = 0)")
        return np.array(ref_value, dtype=float)
    return as_vector(name, value, size).copy()
