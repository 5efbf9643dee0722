"""The flags both scripts take, and what they become: one module for track.py and sweep.py.

:func:`add_run_arguments` adds the flags that describe one run (arm, control, reference,
simulation, ``--preset`` and the listings), each choice list built from the constant that
defines it (the registries of laws and references, the task kinds, integrators, backends,
anti-windup modes); :func:`scenario_from_args` turns them into a
:class:`~stack.scenario.Scenario`; :func:`listing` answers the ``--list-*`` flags. Mistakes
raise :class:`~stack.errors.StackError` (the scripts print one line and exit 2).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import re
from pathlib import Path

import numpy as np

from stack.cli.obstacle_flags import add_collision_arguments, collision_changes
from stack.cli.values import (  # (also imported from here by the other fronts)
    parse_friction,
    parse_mismatch,
    parse_numbers,
    parse_param,
    parse_waypoints,
)
from stack.controllers.base import BACKENDS
from stack.controllers.integral import ANTI_WINDUP
from stack.controllers.plugin import is_plugin, resolve_path
from stack.controllers.registry import GAIN_FLAGS, LAWS, law
from stack.errors import InvalidArgument
from stack.model import catalogue
from stack.presets import PRESET_HELP, PRESETS, preset
from stack.scenario import DEFAULT_CONTROLLER, Scenario
from stack.sim.integrators import INTEGRATORS
from stack.task_space import KINDS
from stack.trajectories.registry import SPACES, TRAJECTORIES

EXIT_OK, EXIT_DIVERGED, EXIT_USAGE = 0, 1, 2
GAIN_HELP = {  # one per generic gain flag (the registry's GAIN_FLAGS)
    "kp": "proportional gain: a scalar or one value per axis, e.g. 4 or 4,8 [1/s² for computed torque, N/m or N·m/rad for PD laws, 1/s for kinematic]",
    "kd": "derivative gain, scalar or per axis [1/s, N·s/m or N·m·s/rad]",
    "ki": "integral gain, scalar or per axis [N/(m·s) or N·m/(rad·s) for the PID laws, 1/s² for kinematic PI]",
}
_DEFAULT = Scenario()  # what a flag left out means (its help says so)


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a usage mistake as one line and exits 2."""

    def error(self, message: str):
        found = re.fullmatch(r"argument (--[\w-]+)(?:/[\w-]+)?: expected one argument",
                             message)
        if found:  # ('--waypoints -0.3,0' reads -0.3,0 as a flag: say how to give it)
            message += f" (a value starting with '-' is written {found.group(1)}=VALUE)"
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def add_run_arguments(p: argparse.ArgumentParser) -> dict:
    """Add the flags that describe one run (arm, control, reference, simulation, --preset and
    the listings) to ``p``; returns its argument groups by name so a caller can add to them
    (``track.py`` adds --out, --no-plot and --quiet to "output"; ``sweep.py`` reuses the rest).
    """
    arm = p.add_argument_group("arm")
    which = arm.add_mutually_exclusive_group()
    which.add_argument(
        "--robot", metavar="NAME", help=f"catalogued arm (default {_DEFAULT.robot}; see --list-robots)"
    )
    which.add_argument("--urdf", metavar="PATH", help="any URDF file instead of a catalogued arm")
    arm.add_argument(
        "--package-dir",
        metavar="DIR",
        action="append",
        help="folder holding the packages of package:// mesh URIs (repeatable)",
    )
    arm.add_argument("--ee", metavar="FRAME", help="end-effector frame (default the arm's)")
    arm.add_argument(
        "--lock",
        metavar="JOINT",
        action="append",
        help="joint to lock out of the model (repeatable)",
    )
    arm.add_argument("--list-robots", action="store_true", help="list the catalogued arms and exit")
    arm.add_argument(
        "--task",
        choices=KINDS,
        help="tracked coordinates: planar X-Y (the 2-link arms' default), 3-D position (the "
        "other arms' default) or 6-D pose, position and orientation [m, rad]",
    )

    ctrl = p.add_argument_group("control")
    ctrl.add_argument(
        "--space", choices=SPACES, help=f"track in joint or task space (default {_DEFAULT.space})"
    )
    ctrl.add_argument(
        "--controller",
        metavar="NAME",
        help=f"control law (default {DEFAULT_CONTROLLER['task']} for task, {DEFAULT_CONTROLLER['joint']} for joint; see --list-controllers), or your own: FILE.py:Class or package.module:Class",
    )
    ctrl.add_argument(
        "--list-controllers", action="store_true", help="list the controllers and exit"
    )
    ctrl.add_argument(
        "--backend",
        choices=BACKENDS,
        help="where the law runs: its compiled kernel where one applies (auto, the default), the kernel or an error (compiled), or its Python body (python)",
    )
    for flag in GAIN_FLAGS:
        ctrl.add_argument(f"--{flag}", metavar="K", help=GAIN_HELP[flag])
    ctrl.add_argument(
        "--gamma",
        metavar="G",
        help="adaptive-computed-torque's adaptation gain Γ: a number (times the identity, default 1), or 'excitation[:RATE]' to shape it by the reference so that every direction it excites adapts at RATE [1/s] (default 0.2)",
    )
    ctrl.add_argument(
        "--projection",
        metavar="{consistent[:DELTA],none}",
        help="what keeps adaptive-computed-torque's estimate plausible after each update: a projection onto physically consistent inertial parameters whenever a body's smallest pseudo-inertia eigenvalue falls below -DELTA times its norm (consistent, the default: DELTA = 1e-3; consistent:0 projects on every step), or none",
    )
    ctrl.add_argument("--horizon", type=int, metavar="N", help="the mpc law's horizon in knots (default 25)")
    ctrl.add_argument("--knot-dt", type=float, metavar="S", help="the mpc law's knot length [s] (default 0.01; 0.02 on the 2-link arms)")
    ctrl.add_argument("--mpc-solver", metavar="{fddp,ddp,csqp}", help="the mpc law's solver: Box-FDDP under the torque limits (fddp, default), Box-DDP (ddp), or CSQP under the torque, velocity and position limits (csqp)")
    ctrl.add_argument("--mpc-iters", type=int, metavar="N", help="the mpc law's solver iterations per solve (default 1: real-time iteration)")
    ctrl.add_argument("--mpc-every", type=int, metavar="N", help="the mpc law solves every N control periods, its Riccati feedback in between (default 1)")
    ctrl.add_argument("--mpc-filter", metavar="{qp,none}", help="the mpc law's command passes the QP laws' one-step limit filter, the torque nearest it (in the inertia metric) that keeps the torque, velocity and position limits at the next control step (qp, the default), or not (none)")
    ctrl.add_argument("--model-urdf", metavar="PATH", help="the law's model from this URDF of the same arm, e.g. identify.py's identified.urdf; the plant stays the --robot/--urdf arm with its --mismatch, --friction, --joint-spring, --torque-ripple (default the arm's own model)")
    ctrl.add_argument("--residual", metavar="DIR", help="learned-computed-torque's learned residual: the --out folder of scripts/learn.py")
    ctrl.add_argument("--residual-at", choices=("reference", "measured"), help="where learned-computed-torque evaluates its residual: at the reference (q_d, v_d, a_d), a feed-forward (default), or at the measured state (q, v) and the commanded acceleration")
    ctrl.add_argument(
        "--anti-windup",
        choices=ANTI_WINDUP,
        help="integral anti-windup for the PID laws (default none, as in the report)",
    )

    ref = p.add_argument_group("reference")
    ref.add_argument(
        "--trajectory",
        metavar="NAME",
        help="reference trajectory (default the report's circle for task, its sine for joint; see --list-trajectories)",
    )
    ref.add_argument(
        "--param",
        metavar="KEY=VALUE",
        action="append",
        help="a trajectory parameter, e.g. radius=0.2 or goal=0.5,1.0 (repeatable)",
    )
    ref.add_argument(
        "--waypoints",
        metavar="Q1;Q2;…",
        help="waypoints for --trajectory waypoints or optimal: comma lists separated by ';', or a CSV file with one waypoint a row; joint values [rad], or with --space task the task's coordinates [m] (mapped by IK along the path)",
    )
    ref.add_argument(
        "--timing",
        choices=("toppra", "ruckig", "fixed"),
        help="how --trajectory waypoints is timed: 'toppra' (time-optimal under the velocity and torque limits, default), 'ruckig' (jerk-limited, each waypoint reached at rest) or 'fixed' (in --param tf=T seconds)",
    )
    ref.add_argument(
        "--torque-margin",
        type=float,
        metavar="F",
        help="fraction of each torque limit toppra (and --trajectory optimal) leaves for feedback (default 0.1)",
    )
    ref.add_argument(
        "--list-trajectories",
        action="store_true",
        help="list the trajectories with their parameters and exit",
    )
    ref.add_argument(
        "--elbow",
        type=int,
        choices=(1, -1),
        help="IK elbow for the 2-link arms: +1 (sin θ2 ≥ 0, the report's) or -1",
    )

    sim = p.add_argument_group("simulation")
    sim.add_argument(
        "--q0",
        metavar="Q",
        help="initial joint positions [rad], comma list, or 'ref' (the reference at t = 0)",
    )
    sim.add_argument(
        "--v0", metavar="V", help="initial joint velocities [rad/s], comma list, or 'ref'"
    )
    sim.add_argument("--duration", type=float, metavar="S", help=f"run length [s] (default {_DEFAULT.duration:g})")
    sim.add_argument(
        "--dt", type=float, metavar="S", help=f"control and integration step [s] (default {_DEFAULT.dt:g})"
    )
    sim.add_argument(
        "--integrator",
        choices=INTEGRATORS,
        help=f"integration scheme (default {_DEFAULT.integrator}; 'report' is the report's own)",
    )
    sim.add_argument(
        "--gravity",
        action=argparse.BooleanOptionalAction,
        help="gravity 9.81 m/s² along −z (default on)",
    )
    sim.add_argument(
        "--friction",
        nargs="+",
        metavar="B C",
        help="plant friction: viscous B [N·m·s/rad] and Coulomb C [N·m], scalars or comma lists; or 'urdf': the URDF's <dynamics damping friction> (default none)",
    )
    sim.add_argument(
        "--compensate-friction",
        nargs="?",
        const="measured",
        choices=("measured", "reference"),
        help="torque laws add the plant's friction model to their command (unknown to them otherwise): B v + C tanh(v / 0.01 rad/s) of the measured v (measured, the default), or of the reference's v_d (reference: a feed-forward, which also breaks a joint away from stiction)",
    )
    sim.add_argument(
        "--implicit-friction",
        action="store_true",
        help="integrate the plant's friction implicitly: the integrator steps the rigid arm, then a backward-Euler friction step (stable for any damping, with stiction: a joint whose stopping impulse is within c·dt sticks); default: friction in every stage's acceleration",
    )
    sim.add_argument(
        "--torque-limit",
        metavar="TAU",
        help="'urdf' (the effort limits, default), 'none', or limits [N·m], scalar or comma list",
    )
    sim.add_argument(
        "--velocity-limit",
        metavar="V",
        help="'urdf' (the URDF's velocity limits, default), 'none', or limits [rad/s], scalar or comma list: what the QP laws keep and every run is measured against (summary.json metrics.limits)",
    )
    sim.add_argument(
        "--limit-scale",
        type=float,
        metavar="S",
        help="multiply the URDF's effort and velocity limits by S (default 1; position limits are not scaled)",
    )
    sim.add_argument(
        "--mismatch",
        nargs=2,
        metavar=("MASS_SCALE", "PAYLOAD"),
        help="plant model error: scale of every link's mass (or comma list per link) and a payload [kg] at the end effector",
    )
    sim.add_argument(
        "--joint-spring",
        nargs=2,
        metavar=("K", "Q0"),
        help="plant-only joint spring −K (q − Q0): stiffness K [N·m/rad] and rest position Q0 [rad], scalars or comma lists per joint (default none)",
    )
    sim.add_argument(
        "--torque-ripple",
        nargs=2,
        metavar=("A", "N"),
        help="plant-only torque ripple A sin(N q): amplitude A [N·m] and N periods per radian [1/rad], scalars or comma lists per joint (default none)",
    )
    sim.add_argument(
        "--position-limits",
        action=argparse.BooleanOptionalAction,
        help="stop joints at their URDF position limits (default off)",
    )
    sim.add_argument(
        "--seed",
        type=int,
        metavar="N",
        help="seed of any randomness (IK restarts); recorded in summary.json (default 0)",
    )

    out = p.add_argument_group("output")
    out.add_argument(
        "--preset",
        metavar="NAME",
        help="one of the report's experiments, report-e1 … report-e12 (flags given beside it override it)",
    )
    out.add_argument("--list-presets", action="store_true", help="list the presets and exit")
    out.add_argument(
        "--log-every",
        type=int,
        metavar="N",
        help="keep every N-th step in the log (log.csv, log.npz, plots) and the last: memory and files N times smaller; the metrics still use every step (default 1)",
    )
    add_collision_arguments(sim)
    return {"arm": arm, "control": ctrl, "reference": ref, "simulation": sim, "output": out}


def _gains_of(spec) -> str:
    """The gain flags a law takes, with its own name where it differs: ``kp (k1), kd (k2)``."""
    return ", ".join(flag if flag == gain else f"{flag} ({gain})"
                     for flag, gain in zip(spec.gain_flags, spec.gains))


def listing(args) -> str | None:
    """The text a ``--list-*`` flag asks for, or None when none is given."""
    if args.list_controllers:
        lines = [
            f"{name:18s} {spec.description}; gains: {_gains_of(spec) or 'none'}"
            f"{'; compiled kernel' if spec.kernel else ''}"
            for name, spec in LAWS.items()
        ]
        lines.append(f"{'FILE.py:Class':18s} a law of your own (a subclass of "
                     "stack.controllers.Controller), or package.module:Class")
        return "\n".join(lines)
    if args.list_presets:
        width = max(map(len, PRESETS))
        return "\n".join(f"{name:{width}s} {PRESET_HELP[name]}" for name in PRESETS)
    if args.list_trajectories:
        lines = []
        for name, spec in TRAJECTORIES.items():
            keys = ", ".join(spec.params) or "no parameters"
            lines.append(f"{name:14s} [{spec.space}] {spec.help} ({keys})")
        return "\n".join(lines)
    if args.list_robots:
        return "\n".join(
            f"{name:14s} {nv} DOF, end effector {ee!r}: {description}"
            for name, nv, ee, description in catalogue.list_arms()
        )
    return None


def scenario_from_args(args) -> Scenario:
    """A preset (or the defaults) with every flag the user gave applied on top."""
    base = preset(args.preset) if args.preset else Scenario()
    changes: dict = {}
    if args.robot or args.urdf:
        changes["robot"] = args.robot or args.urdf
    if args.package_dir:
        changes["package_dirs"] = tuple(args.package_dir)
    if args.lock:
        changes["lock"] = tuple(args.lock)
    if args.controller is not None:
        changes["controller"] = resolve_path(args.controller)
    for name in (
        "ee",
        "task",
        "space",
        "backend",
        "trajectory",
        "anti_windup",
        "gamma",
        "projection",
        "duration",
        "dt",
        "integrator",
        "gravity",
        "seed",
        "elbow",
        "position_limits",
        "log_every",
        "limit_scale",
        "horizon",
        "knot_dt",
        "mpc_solver",
        "mpc_iters",
        "mpc_every",
        "mpc_filter",
        "residual_at",
    ):
        value = getattr(args, name)
        if value is not None:
            changes[name] = value
    for name in GAIN_FLAGS:
        if getattr(args, name) is not None:
            changes[name] = parse_numbers(getattr(args, name))
    if args.param:
        changes["params"] = {**base.params, **dict(parse_param(p) for p in args.param)}
    waypoint_options = {"points": args.waypoints and parse_waypoints(args.waypoints),
                        "timing": args.timing, "margin": args.torque_margin}
    if args.waypoints and (args.space or base.space) == "task":
        waypoint_options["space"] = "task"  # --space task: the waypoints are task coordinates
    given = changes.get("params", base.params)
    if args.timing == "fixed" and "tf" not in given and args.duration is not None:
        waypoint_options["tf"] = args.duration  # --timing fixed --duration T: the path in T
    waypoint_options = {k: v for k, v in waypoint_options.items() if v is not None}
    if waypoint_options:
        changes["params"] = {**changes.get("params", base.params), **waypoint_options}
    for name in ("q0", "v0"):
        text = getattr(args, name)
        if text is not None:
            changes[name] = (
                "ref" if text.strip() == "ref" else np.atleast_1d(parse_numbers(text)).tolist()
            )
            if name == "q0":
                changes["q0_offset"] = 0.0
    if args.friction:
        changes["friction"] = parse_friction(args.friction)
    if args.compensate_friction:
        # (True for the measured velocity, as before the choice existed: sweep identities keep)
        changes["compensate_friction"] = (True if args.compensate_friction == "measured"
                                          else args.compensate_friction)
    if args.implicit_friction:
        changes["implicit_friction"] = True
    if args.torque_limit is not None:
        text = args.torque_limit.strip()
        try:
            changes["torque_limit"] = text if text in ("urdf", "none") else parse_numbers(text)
        except InvalidArgument:
            raise InvalidArgument(
                f"--torque-limit {text!r}: give 'urdf' (the effort limits), 'none', or limits "
                "[N·m], one value or a comma list"
            ) from None
    if args.velocity_limit is not None:
        text = args.velocity_limit.strip()
        try:
            changes["velocity_limit"] = (text if text in ("urdf", "none")
                                         else parse_numbers(text))
        except InvalidArgument:
            raise InvalidArgument(
                f"--velocity-limit {text!r}: give 'urdf' (the URDF's velocity limits), 'none', "
                "or limits [rad/s], one value or a comma list"
            ) from None
    if args.mismatch:
        changes["mass_scale"], changes["payload"] = parse_mismatch(args.mismatch)
    for name in ("joint_spring", "torque_ripple"):
        if getattr(args, name):
            changes[name] = tuple(parse_numbers(x) for x in getattr(args, name))
    for name in ("residual", "model_urdf"):  # (absolute: a sweep's workers find them)
        if getattr(args, name) is not None:
            changes[name] = str(Path(getattr(args, name)).expanduser().resolve())
    if args.preset:  # what a preset set for its own trajectory or law does not carry over
        if args.trajectory and args.trajectory != base.trajectory:
            user_params = dict(parse_param(p) for p in args.param or ())
            changes["params"] = user_params
        if args.controller and args.controller != base.controller:
            accepted = law(args.controller).gain_flags
            for gain in GAIN_FLAGS:
                if gain not in changes and gain not in accepted:
                    changes[gain] = None
            if not hasattr(law(args.controller).cls, "set_preview"):  # a preset's mpc options
                for name in ("horizon", "knot_dt", "mpc_solver", "mpc_iters", "mpc_every",
                             "mpc_filter"):
                    changes.setdefault(name, None)
    changes.update(collision_changes(args))
    return base.replace(**changes)


def default_out_dir(scenario: Scenario, root: Path = Path("runs")) -> Path:
    """A new folder per run under ``runs/``: never an earlier run's.

    Its name is the time, then the preset or the arm and the law (a user's law by its file's
    stem and class), in characters any file system takes.
    """
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    controller = scenario.controller or scenario.space
    if is_plugin(controller):
        target, _, cls = controller.rpartition(":")
        controller = f"{Path(target).stem if target.endswith('.py') else target}.{cls}"
    label = scenario.preset or f"{Path(str(scenario.robot)).stem}-{controller}"
    label = re.sub(r"[^A-Za-z0-9._-]+", "_", label)
    candidate = root / f"{stamp}-{label}"
    n = 1
    while candidate.exists():
        n += 1
        candidate = root / f"{stamp}-{label}-{n}"
    return candidate


