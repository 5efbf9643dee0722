"""Argument parsing and the main job of ``scripts/sweep.py``.

The flags that describe a run are track.py's own (:func:`stack.cli.args.add_run_arguments`): they
fix the quantities that are not swept. Exit status: 0 when every point is recorded (diverged
or failed points included: they are results), 2 for a user's mistake (one line on stderr, no
traceback), 1 when worker processes died (finished points kept), 130 on Ctrl-C and 143 on
SIGTERM (finished points kept; rerun the same command with the same --out to resume).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from stack.cli.args import (
    EXIT_OK,
    EXIT_USAGE,
    OneLineParser,
    add_run_arguments,
    default_out_dir,
    listing,
    scenario_from_args,
)
from stack.cli.console import one_line_warnings
from stack.errors import InvalidArgument, StackError
from stack.output import interrupts
from stack.sweep.core import run_sweep
from stack.sweep.execute import WorkersLost
from stack.sweep.grid import (
    GAINS,
    MAX_POINTS,
    PARAMETERS,
    SweepSpec,
    parse_grid,
    parse_random,
)
from stack.sweep.plots import tracked_metric
from stack.sweep.results import METRICS
from stack.sweep.stability import SAMPLES

EXIT_FAILED = 1
DEFAULT_SAMPLES = 20
PLOT_METRICS = tuple(m for m in METRICS if m != "diverged") + ("max_real_eig",)

EPILOG = f"""\
swept parameters (NAME):
{chr(10).join(f"  {name:11s} {text}" for name, text in PARAMETERS.items())}

examples:
  sweep.py --space joint --grid kp=1:25:5 --grid kd=1:25:5 --duration 5
  sweep.py --space task --controller task-pid-gravity --grid ki=0:2:5 --grid mass_scale=0.8:1.4:4
  sweep.py --space joint --random kp=1:50 --random kd=1:20 --samples 64 --seed 3 --dask local
  sweep.py --preset report-e6 --grid dt=0.002:0.05:8 --out sweeps/e6-dt   (rerun to resume)

outputs in --out: results.csv (one row per point: point, the swept parameters, seed, the
metrics of summary.json, linear_stable, max_real_eig, error), sweep.json (the sweep's
definition), heatmap.png (two or more parameters) and sensitivity.png.
"""


def build_parser(prog: str = "sweep.py") -> argparse.ArgumentParser:
    p = OneLineParser(
        prog=prog,
        description="Sweep gains, model mismatch, initial offsets or dt over a grid or random "
        "samples: one rollout per point (any controller, arm and trajectory track.py "
        "accepts; its flags fix what is not swept), a linear stability verdict beside each, "
        "results.csv, sweep.json and plots.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        conflict_handler="resolve",  # --seed is redefined below with the sweep's meaning
    )
    groups = add_run_arguments(p)
    sw = p.add_argument_group("sweep")
    sw.add_argument(
        "--grid",
        metavar="NAME=START:STOP:COUNT",
        action="append",
        help="COUNT evenly spaced values of NAME from START to STOP inclusive; repeatable: "
        "the points are the product of the grids (the last one varying fastest)",
    )
    sw.add_argument(
        "--random",
        metavar="NAME=LOW:HIGH",
        action="append",
        help="NAME drawn uniformly in [LOW, HIGH) at each of --samples points; repeatable",
    )
    sw.add_argument(
        "--samples",
        type=int,
        metavar="N",
        help=f"number of random points (with --random; default {DEFAULT_SAMPLES})",
    )
    sw.add_argument(
        "--seed",
        type=int,
        metavar="N",
        help="seed of the random points and of each point's own seed (a function of this seed "
        "and the point index, recorded in the 'seed' column; default 0)",
    )
    sw.add_argument(
        "--max-points",
        type=int,
        metavar="N",
        help=f"refuse a sweep of more than N points (default {MAX_POINTS:,}); counted from the "
        "flags, before any point is made",
    )
    sw.add_argument(
        "--stability-samples",
        type=int,
        metavar="N",
        help=f"reference times (t = 0 to the end) at which the closed loop is linearised "
        f"(default {SAMPLES}; 1: t = 0 only; 0: no stability analysis)",
    )
    sw.add_argument(
        "--metric",
        choices=PLOT_METRICS,
        metavar="NAME",
        help="metric of the plots (default task_rms with a task space, else joint_rms); one "
        f"of {', '.join(PLOT_METRICS)}",
    )
    ex = p.add_argument_group("execution")
    ex.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="local worker processes (default all cores; 1: in this process); with --dask "
        "local, the number of Dask workers",
    )
    ex.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run on the Dask cluster whose scheduler is ADDRESS (e.g. tcp://10.0.0.5:8786; "
        "its workers must import stack), or 'local': a LocalCluster on 127.0.0.1",
    )
    out = groups["output"]
    out.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default a new folder under sweeps/); an existing sweep's folder "
        "resumes it: the points already recorded are not run again",
    )
    out.add_argument("--no-plot", action="store_true", help="write no PNG plots")
    out.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def spec_from_args(args) -> SweepSpec:
    grid = tuple(parse_grid(s) for s in args.grid or ())
    random = tuple(parse_random(s) for s in args.random or ())
    if args.samples is not None and not random:
        raise InvalidArgument("--samples applies to --random sweeps")
    samples = (args.samples if args.samples is not None else DEFAULT_SAMPLES) if random else 0
    limit = MAX_POINTS if args.max_points is None else args.max_points
    if limit < 1:
        raise InvalidArgument(f"--max-points must be ≥ 1, got {limit}")
    return SweepSpec(grid, random, samples, args.seed if args.seed is not None else 0, limit)


def _check_fixed(args, spec: SweepSpec) -> None:
    for name in (*GAINS, "dt"):
        if name in spec.parameters and getattr(args, name) is not None:
            raise InvalidArgument(f"{name} is both swept and fixed (--{name}): give one")


def _fmt(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def summary(result, spec: SweepSpec, elapsed: float, metric: str | None) -> str:
    rows = result.rows
    params = spec.parameters
    lines = [
        f"sweep: {len(rows)} points over {' × '.join(params)} ({result.ran} run now, "
        f"{result.resumed} already done) · {result.diverged} diverged · {result.failed} "
        f"failed · {elapsed:.3g} s"
    ]
    metric = metric or tracked_metric(rows)
    scored = [r for r in rows if r.get(metric) is not None and not r.get("diverged")]
    if scored:
        best = min(scored, key=lambda r: r[metric])
        at = ", ".join(f"{p}={_fmt(best[p])}" for p in params)
        lines.append(f"best {metric} {best[metric]:.4g} at {at} (point {best['point']})")
    verdicts = [r for r in rows if r.get("linear_stable") is not None]
    if verdicts:
        stable = sum(1 for r in verdicts if r["linear_stable"])
        disagree = sum(
            1 for r in verdicts if r.get("diverged") is not None
            and r["linear_stable"] == r["diverged"]
        )
        lines.append(
            f"linear verdict: {stable} stable, {len(verdicts) - stable} unstable; disagrees "
            f"with the simulation (diverged) at {disagree} point(s)"
        )
    files = ", ".join(p.name for p in result.plots)
    lines.append(f"results: {result.csv}" + (f" · plots: {files}" if files else ""))
    return "\n".join(lines)


def main(argv: list[str] | None = None, prog: str = "sweep.py", on_row=None) -> int:
    # SIGTERM stops the sweep as Ctrl-C does (exit 143)
    with interrupts.handled(), one_line_warnings(prog):
        try:
            return _main(argv, prog, on_row)
        except BrokenPipeError:  # the reader of stdout went away (sweep.py | head)
            interrupts.quiet_broken_pipe()
            return EXIT_OK


def _main(argv, prog: str, on_row) -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    out = None
    try:
        text = listing(args)
        if text is not None:
            print(text)
            return EXIT_OK
        spec = spec_from_args(args)
        _check_fixed(args, spec)
        base = scenario_from_args(args)
        out = Path(args.out) if args.out else default_out_dir(base, root=Path("sweeps"))
        started = time.perf_counter()
        result = run_sweep(
            base,
            spec,
            out,
            workers=args.workers,
            dask=args.dask,
            stability_samples=SAMPLES if args.stability_samples is None
            else args.stability_samples,
            plot=not args.no_plot,
            metric=args.metric,
            progress=not args.quiet,
            on_row=on_row,
            command=[prog, *(sys.argv[1:] if argv is None else argv)],
        )
    except WorkersLost as exc:
        print(f"{prog}: error: {exc} (--out {out})", file=sys.stderr)
        return EXIT_FAILED
    except StackError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"{prog}: error: cannot write the sweep to {out}: {exc.strerror or exc}",
              file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:
        name = interrupts.signal_name(exc)
        if out is None or not (out / "sweep.json").is_file():
            print(f"{prog}: interrupted ({name}) before any point ran; nothing written",
                  file=sys.stderr)
        else:
            done, total = _progress_of(out)
            print(
                f"{prog}: interrupted ({name}): {done} of {total} points saved in {out}; run "
                f"the same command with --out {out} to resume",
                file=sys.stderr,
            )
        return interrupts.exit_status(exc)
    if not args.quiet:
        print(summary(result, spec, time.perf_counter() - started, args.metric))
    return EXIT_OK


def _progress_of(out: Path | None) -> tuple[str, str]:
    try:
        spec = json.loads((out / "sweep.json").read_text())
        return str(spec.get("done", "?")), str(spec.get("points", "?"))
    except (OSError, TypeError, ValueError):
        return "?", "?"
