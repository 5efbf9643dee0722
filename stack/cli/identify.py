"""The main job of ``scripts/identify.py``: identify an arm's dynamic parameters.

Excites the simulated plant (``--robot``/``--urdf``, ``--mismatch``, ``--friction`` as in
``track.py``; ``--noise`` on its sensors) with an optimised Fourier series, or reads an earlier
run's log (``--log DIR``), and writes into ``--out``: ``identified.urdf``, ``parameters.csv``,
``report.json`` and ``torques_heldout.png``. Exit status 0, or 2 for a user's mistake (one
line on stderr). The simulated plant runs without torque limits: its recorded torque is the
servo's command, all of which the arm feels.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from stack.cli.args import (
    EXIT_OK,
    OneLineParser,
    parse_friction,
    parse_mismatch,
    resolve_path,
)
from stack.cli.console import run_guarded
from stack.errors import InvalidArgument
from stack.output import interrupts

# identification runs to reproduce, by name (--preset): flags given beside one override it
PRESETS = {
    "ur5-payload": dict(robot="ur5", mismatch=["1", "1.0"], friction=["0.5", "0.3"]),
    "ur5-payload-noisy": dict(robot="ur5", mismatch=["1", "1.0"], friction=["0.5", "0.3"],
                              noise=[1e-5, 0.5]),
}
PRESET_HELP = {
    "ur5-payload": "UR5 carrying an unknown 1 kg payload, friction B 0.5 C 0.3: the base "
                   "parameters to about 1e-9, noise-free",
    "ur5-payload-noisy": "the same with sensor noise σ_q = 1e-5 rad, σ_τ = 0.5 N·m: σ reported "
                         "with each parameter",
}


def build_parser(prog: str = "identify.py") -> OneLineParser:
    p = OneLineParser(prog=prog, description="Identify an arm's base inertial and friction "
                      "parameters from a simulated excitation or an earlier run's log, and "
                      "write a URDF with the identified inertials.")
    p.add_argument("--preset", metavar="NAME",
                   help="a named identification run (see --list-presets); flags given beside "
                   "it override its values")
    p.add_argument("--list-presets", action="store_true", help="list the presets and exit")
    arm = p.add_argument_group("arm")
    which = arm.add_mutually_exclusive_group()
    which.add_argument("--robot", metavar="NAME", help="catalogued arm (default ur5)")
    which.add_argument("--urdf", metavar="PATH", help="any URDF file instead")
    arm.add_argument("--package-dir", metavar="DIR", action="append",
                     help="folder holding the packages of package:// mesh URIs (repeatable)")
    arm.add_argument("--lock", metavar="JOINT", action="append",
                     help="joint to lock out of the model (repeatable)")
    plant = p.add_argument_group("the simulated plant (the truth to find)")
    plant.add_argument("--mismatch", nargs=2, metavar=("MASS_SCALE", "PAYLOAD"),
                       help="scale of every link's mass (or comma list per link) and a payload "
                       "[kg] at the end effector, in the plant only (default 1 0)")
    plant.add_argument("--friction", nargs="+", metavar="B C",
                       help="plant friction: viscous B [N·m·s/rad] and Coulomb C [N·m], or "
                       "'urdf' (default urdf)")
    plant.add_argument("--noise", nargs=2, type=float, metavar=("SIGMA_Q", "SIGMA_TAU"),
                       help="sensor noise: position [rad] and torque [N·m] standard deviations "
                       "(default 0 0)")
    exc = p.add_argument_group("excitation")
    exc.add_argument("--duration", type=float, metavar="S", help="recorded time [s] (default 10)")
    exc.add_argument("--dt", type=float, metavar="S", help="sampling period [s] (default 0.001)")
    exc.add_argument("--harmonics", type=int, metavar="L",
                     help="Fourier harmonics per joint (default 5)")
    exc.add_argument("--period", type=float, metavar="S",
                     help="the series' period [s] (default 10)")
    exc.add_argument("--limit-scale", type=float, metavar="S",
                     help="scale of the velocity limits and of the 5 rad/s² acceleration limit "
                     "the excitation keeps (default 1)")
    exc.add_argument("--maxiter", type=int, metavar="N",
                     help="iterations of the excitation's optimisation (default 60)")
    exc.add_argument("--seed", type=int, metavar="N", help="seed of the start and noise (0)")
    exc.add_argument("--log", metavar="DIR",
                     help="identify from an earlier run's log.npz instead (a torque run)")
    est = p.add_argument_group("estimation")
    est.add_argument("--cutoff", type=float, metavar="HZ",
                     help="zero-phase low-pass of q and τ before differentiating (default: "
                     "none for noise-free data, 20 Hz otherwise)")
    out = p.add_argument_group("output")
    out.add_argument("--out", metavar="DIR", help="output folder (default runs/identify-<arm>)")
    out.add_argument("--overwrite", action="store_true",
                     help="replace an identification already in --out")
    out.add_argument("--no-plot", action="store_true", help="write no plot")
    out.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


OUTPUTS = ("identified.urdf", "parameters.csv", "report.json", "torques_heldout.png")


def main(argv: list[str] | None = None, prog: str = "identify.py") -> int:
    return run_guarded(prog, lambda: _main(argv, prog))


def _main(argv, prog: str) -> int:
    from stack.identification.pipeline import Options, identify, write_outputs
    from stack.model.robot import load_robot
    from stack.sim import Friction, Mismatch, Plant

    args = build_parser(prog).parse_args(argv)
    if args.list_presets:
        print("\n".join(f"{name:18s} {PRESET_HELP[name]}" for name in PRESETS))
        return EXIT_OK
    if args.preset is not None:
        _apply_preset(args)
    name = args.robot or (resolve_path(args.urdf) if args.urdf else "ur5")
    robot = load_robot(name, package_dirs=list(args.package_dir or ()),
                       locked_joints=list(args.lock or ()))
    out = Path(args.out or f"runs/identify-{Path(str(name)).stem}")
    found = [n for n in OUTPUTS if (out / n).exists()]
    if found and not args.overwrite:
        raise InvalidArgument(f"--out {str(out)!r} already holds an identification "
                              f"({', '.join(found)}); give a new folder or --overwrite")
    options = Options()
    for key in ("duration", "dt", "harmonics", "period", "maxiter", "seed", "cutoff",
                "limit_scale"):
        value = getattr(args, key)
        if value is not None:
            setattr(options, key, value)
    if args.noise:
        options.noise = tuple(args.noise)
    _check(options)
    log = plant = None
    if args.log:
        if args.mismatch or args.friction or args.noise:
            raise InvalidArgument("--log identifies from a recorded run: --mismatch, "
                                  "--friction and --noise describe a simulated one; drop "
                                  "them")
        log = _read_log(Path(args.log), robot)
    else:
        scale, payload = parse_mismatch(args.mismatch) if args.mismatch else (1.0, 0.0)
        friction = parse_friction(args.friction) if args.friction else "urdf"
        plant = Plant(robot, friction=Friction.of(robot, friction), torque_limit="none",
                      mismatch=Mismatch(scale, payload),
                      limit_scale=options.limit_scale)
    result = identify(robot, plant, options, log=log)
    result.report["preset"] = args.preset
    if plant is not None:  # what the simulated truth was, to rerun it
        result.report["plant"] = {"mismatch": [scale, payload],
                                  "friction": {"b": plant.friction.b.tolist(),
                                               "c": plant.friction.c.tolist()}}
    with interrupts.deferred():
        write_outputs(result, out, plot=not args.no_plot)
    if not args.quiet:
        print(summary(result, out))
    return EXIT_OK


def _apply_preset(args) -> None:
    """Fill the flags left out with the preset's values (InvalidArgument for an unknown one)."""
    if args.preset not in PRESETS:
        raise InvalidArgument(f"unknown preset {args.preset!r}; presets: {', '.join(PRESETS)}")
    for key, value in PRESETS[args.preset].items():
        if getattr(args, key) is None and not (key == "robot" and args.urdf):
            setattr(args, key, value)


def _check(o) -> None:
    for key in ("duration", "dt", "period", "limit_scale"):
        value = getattr(o, key)
        if not (np.isfinite(value) and value > 0):
            raise InvalidArgument(f"--{key.replace('_', '-')} must be positive, got {value}")
    if o.harmonics < 1 or o.maxiter < 0:
        raise InvalidArgument("--harmonics takes a whole number ≥ 1 and --maxiter ≥ 0")
    if o.duration < 2.0:
        raise InvalidArgument(f"--duration {o.duration:g} s is too short to identify from; "
                              "give 2 s or more")
    if any(x < 0 for x in o.noise):
        raise InvalidArgument(f"--noise takes non-negative σ [rad, N·m], got {o.noise}")


MIN_LOG_SAMPLES = 100  # a log of fewer samples is refused (the filter and the held-out part)


def _read_log(folder: Path, robot) -> dict:
    """The ``t``, ``q``, ``tau`` and ``dt`` of the torque run's ``log.npz`` in ``folder``,
    checked: ``t`` n ≥ MIN_LOG_SAMPLES times dt [s] apart (every control step), ``q`` [rad]
    and ``tau`` [N·m] n rows of the arm's nv joints, every value finite, a run of this arm.
    Anything else (a file that is not such a log, cut short, of another shape) raises
    InvalidArgument naming the folder and what is wrong."""
    path = folder / "log.npz"
    where = f"--log {str(folder)!r}"
    if not path.is_file():
        raise InvalidArgument(f"{where}: no log.npz there (give a run's folder)")
    try:
        with np.load(path, allow_pickle=False) as data:
            files = set(data.files)
            if "tau" not in files:
                raise InvalidArgument(f"{where} is a kinematic run: it has no torques to "
                                      "identify from")
            missing = [k for k in ("t", "q", "dt") if k not in files]
            if missing:
                raise InvalidArgument(f"{where}: its log.npz has no {', '.join(missing)}: it "
                                      "is not a run's log")
            log = {k: data[k] for k in ("t", "q", "tau", "dt")}
            text = str(data["settings"]) if "settings" in files else "{}"
    except InvalidArgument:
        raise
    except Exception as exc:  # (a file cut short, not a zip, pickled or foreign data)
        detail = " ".join(str(exc).split())[:200]
        raise InvalidArgument(f"{where}: cannot read its log.npz ({type(exc).__name__}: "
                              f"{detail}); give the folder of a run track.py wrote") from None
    try:
        settings = json.loads(text)
    except ValueError:
        settings = None
    if not isinstance(settings, dict):
        raise InvalidArgument(f"{where}: its settings are not a run's (a JSON object)")
    _check_log_arrays(where, log, robot)
    if settings.get("robot") not in (None, robot.name):
        raise InvalidArgument(f"{where} is a run of {settings['robot']!r}, not "
                              f"of {robot.name!r}: give the same --robot or --urdf")
    log["settings"] = settings  # (the run's record, for a caller that needs more)
    return log


def _check_log_arrays(where: str, log: dict, robot) -> None:
    """The checks of :func:`_read_log` on the arrays (InvalidArgument for the first failed)."""
    for key in ("t", "q", "tau", "dt"):
        if log[key].dtype.kind not in "iuf":
            raise InvalidArgument(f"{where}: its {key} holds {log[key].dtype} values, not "
                                  "real numbers")
    t, q, tau, dt = log["t"], log["q"], log["tau"], log["dt"]
    if dt.shape != () or not (np.isfinite(dt) and dt > 0):
        raise InvalidArgument(f"{where}: its dt is {dt.tolist()!r}, not a positive time step "
                              "[s]")
    if t.ndim != 1:
        raise InvalidArgument(f"{where}: its t has shape {t.shape}; a log's t is one row of "
                              "times [s]")
    n, nv = len(t), robot.nv
    if q.ndim == 2 and q.shape[0] == n and q.shape[1] != nv:
        raise InvalidArgument(f"{where} has {q.shape[1]} joints; the arm {robot.name!r} has "
                              f"{nv}")
    for key, values in (("q", q), ("tau", tau)):
        if values.shape != (n, nv):
            raise InvalidArgument(f"{where}: its {key} has shape {values.shape}; a log of "
                                  f"{robot.name!r} with {n} samples has ({n}, {nv})")
    for key, values in (("t", t), ("q", q), ("tau", tau)):
        bad = np.flatnonzero(~np.all(np.isfinite(values), axis=tuple(range(1, values.ndim))))
        if len(bad):
            raise InvalidArgument(f"{where}: its {key} is not finite at sample {bad[0] + 1} "
                                  "(a run that diverged?); identify from a run that did not")
    steps = np.diff(t)
    if n > 1 and not np.allclose(steps, float(dt), rtol=1e-6, atol=0.0):
        raise InvalidArgument(f"{where}: its samples are {np.median(steps):.6g} s apart but its "
                              f"dt is {float(dt):.6g} s: identification needs every control "
                              "step (a run without --log-every)")
    if n < MIN_LOG_SAMPLES:
        raise InvalidArgument(f"{where} has {n} samples; identification needs at least "
                              f"{MIN_LOG_SAMPLES}: record longer")


def summary(result, out: Path) -> str:
    r = result.report
    rms = r["heldout_torque_rms"]
    lines = [f"{result.robot.name}: {r['base_parameters']} base parameters from "
             f"{r['samples_used']} of {r['samples']} samples; condition number "
             f"{r['condition_number']:.3g}; fit residual {r['fit_residual_rms']:.3g} N·m; "
             f"identification {r['identification_time_s']:.2f} s",
             f"held-out torque RMS [N·m]: identified {rms['identified']:.4g}, nominal "
             f"{rms['nominal']:.4g}"]
    if "true_base_error" in r:
        e = r["true_base_error"]
        within = (f"; {100 * e['within_3_sigma']:.0f} % within 3σ" if "within_3_sigma" in e
                  else "")
        lines.append(f"against the true plant: largest base-parameter error "
                     f"{e['max_relative_to_largest']:.3g} of the largest parameter{within}")
    packages = "".join(f" --package-dir {d}" for d in result.robot.package_dirs)
    lines.append(f"outputs: {out} (run it: python scripts/track.py --urdf "
                 f"{out / 'identified.urdf'}{packages})")
    return "\n".join(lines)
