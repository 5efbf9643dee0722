"""The main job of ``scripts/learn.py``: learn an arm's residual torque from its run logs.

Reads each ``--log DIR`` (a torque run's log.npz, checked as ``identify.py --log`` checks it),
computes r = τ − τ_model(q, v, a) against the model the runs' law used (the arm's URDF, or the
runs' ``--model-urdf``), fits a Gaussian process per joint (:mod:`stack.learning.fit`) and
writes into ``--out``: ``residual.npz``, ``report.json`` and ``residual_heldout.png``. Exit
status 0, or 2 for a user's mistake (one line on stderr).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from stack.cli.args import EXIT_OK, OneLineParser
from stack.cli.console import run_guarded
from stack.errors import InvalidArgument
from stack.output import interrupts


def build_parser(prog: str = "learn.py") -> OneLineParser:
    p = OneLineParser(prog=prog, description="Learn the residual torque r = τ − τ_model(q, v, "
                      "a) of an arm from its run logs by Gaussian-process regression, for "
                      "--controller learned-computed-torque --residual OUT.")
    p.add_argument("--log", metavar="DIR", nargs="+", action="extend", required=True,
                   help="run folders (track.py's --out) of torque laws on the same arm and "
                   "model; repeatable")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/learn-<arm>)")
    arm = p.add_argument_group("arm (default the logs')")
    which = arm.add_mutually_exclusive_group()
    which.add_argument("--robot", metavar="NAME", help="catalogued arm the logs ran")
    which.add_argument("--urdf", metavar="PATH", help="the URDF the logs ran instead")
    arm.add_argument("--package-dir", metavar="DIR", action="append",
                     help="folder holding the packages of package:// mesh URIs (repeatable)")
    arm.add_argument("--model-urdf", metavar="PATH",
                     help="the model the residual is relative to (default: the logs' "
                     "--model-urdf, else the arm's own URDF)")
    fit = p.add_argument_group("fit")
    fit.add_argument("--inducing", type=int, metavar="N",
                     help="at most N inducing points (farthest-point sampling; default 100)")
    fit.add_argument("--restarts", type=int, metavar="N",
                     help="more starts of the marginal-likelihood optimiser (default 0)")
    fit.add_argument("--cutoff", type=float, metavar="HZ",
                     help="zero-phase low-pass of q and τ before differentiating (default 20)")
    fit.add_argument("--seed", type=int, metavar="N", help="seed of the restarts (default 0)")
    out = p.add_argument_group("output")
    out.add_argument("--overwrite", action="store_true",
                     help="replace a residual already in --out")
    out.add_argument("--no-plot", action="store_true", help="write no plot")
    out.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def main(argv: list[str] | None = None, prog: str = "learn.py") -> int:
    return run_guarded(prog, lambda: _main(argv, prog))


def _main(argv, prog: str) -> int:
    args = build_parser(prog).parse_args(argv)
    fit, out = learn(args)
    if not args.quiet:
        print(summary(fit, out))
    return EXIT_OK


def _peek_settings(folder: Path) -> dict:
    """The settings of a log, or {} where they cannot be read (_read_log then says why)."""
    if not (folder / "log.npz").is_file():
        raise InvalidArgument(f"--log {str(folder)!r}: no log.npz there (give a run's folder)")
    try:
        with np.load(folder / "log.npz", allow_pickle=False) as data:
            settings = json.loads(str(data["settings"]))
        return settings if isinstance(settings, dict) else {}
    except Exception:
        return {}


def _arm(args, first: dict, where: str):
    """The arm the logs ran (the flags', else the first log's catalogued one)."""
    from stack.model import catalogue
    from stack.model.robot import load_robot

    gravity = bool(first.get("gravity", True))
    dirs = list(args.package_dir or ())
    if args.robot or args.urdf:
        return load_robot(args.robot or args.urdf, package_dirs=dirs, gravity=gravity)
    name = first.get("robot")
    if name is None:
        raise InvalidArgument(f"{where}: its settings name no arm; give --robot or --urdf")
    if name not in [a[0] for a in catalogue.list_arms()]:
        raise InvalidArgument(f"{where} is a run of {name!r}, not a catalogued arm: give its "
                              "--urdf PATH")
    return load_robot(name, package_dirs=dirs, gravity=gravity)


def learn(args):
    """Read the logs, fit, write (see the module docstring); returns (Fit, out folder)."""
    from stack.cli.identify import _read_log
    from stack.identification.regressor import model_parameters
    from stack.learning.data import DEFAULT_CUTOFF, samples_of
    from stack.learning.fit import INDUCING, fit_residual
    from stack.learning.outputs import OUTPUTS, write_outputs
    from stack.model.controller_model import load_controller_model

    folders = [Path(d) for d in args.log]
    first = _peek_settings(folders[0])
    robot = _arm(args, first, f"--log {str(folders[0])!r}")
    logs = [_read_log(folder, robot) for folder in folders]
    for key, flag in (("gravity", "--gravity"), ("model_urdf", "--model-urdf")):
        values = {json.dumps(log["settings"].get(key)) for log in logs}
        if len(values) > 1:
            raise InvalidArgument(f"the logs differ in {flag} ({', '.join(sorted(values))}): "
                                  "learn from runs of one arm and model")
    model_urdf = args.model_urdf or logs[0]["settings"].get("model_urdf")
    model, _ = load_controller_model(robot, None, model_urdf)
    cutoff = DEFAULT_CUTOFF if args.cutoff is None else args.cutoff
    samples = None
    for i, log in enumerate(logs):
        s = samples_of(model.model, log, i, cutoff)
        samples = s if samples is None else samples + s
    out = Path(args.out or f"runs/learn-{robot.name}")
    found = [n for n in OUTPUTS if (out / n).exists()]
    if found and not args.overwrite:
        raise InvalidArgument(f"--out {str(out)!r} already holds a residual ({', '.join(found)}"
                              "); give a new folder or --overwrite")
    meta = {"robot": robot.name, "model": model.name, "model_urdf": model_urdf,
            "joints": list(model.joint_names),
            "gravity": float(np.linalg.norm(model.model.gravity.linear)),
            "logs": [str(f.resolve()) for f in folders], "filter_cutoff_hz": cutoff,
            "model_theta": model_parameters(model.model).tolist()}
    fit = fit_residual(samples, meta,
                       inducing=INDUCING if args.inducing is None else args.inducing,
                       restarts=0 if args.restarts is None else args.restarts,
                       seed=args.seed or 0)
    with interrupts.deferred():
        write_outputs(fit, out, plot=not args.no_plot)
    return fit, out


def summary(fit, out: Path) -> str:
    r = fit.report
    rms, cal, n = r["heldout_rms"], r["calibration"], r["samples"]
    joints = ", ".join(f"{b:.3g} → {a:.3g}" for b, a in zip(rms["before"], rms["after"]))
    return "\n".join([
        f"{fit.model.meta['model']}: {n['training']} training samples, {n['inducing']} "
        f"inducing, {n['held_out']} held out; fit {r['training_time_s']:.2f} s",
        f"held-out residual RMS [N·m] per joint, model → learned: {joints}",
        f"calibration: {100 * cal['within_2_sigma_all']:.1f} % of held-out residuals within "
        "2σ̂",
        f"outputs: {out} (run it: python scripts/track.py ... --controller "
        f"learned-computed-torque --residual {out})"])
