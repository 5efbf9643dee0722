"""The main job of ``scripts/track.py``: one run, its summary, its files and its views.

Exit status: 0 on success, 2 for a user's mistake (one line on stderr naming the problem and
the valid choices, no traceback), 1 when the run diverges (time and cause printed, the partial
log saved).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from stack.cli import plot_child
from stack.cli.args import (
    EXIT_DIVERGED,
    EXIT_OK,
    EXIT_USAGE,
    OneLineParser,
    add_run_arguments,
    default_out_dir,
    listing,
    scenario_from_args,
)
from stack.errors import InvalidArgument, StackError
from stack.scenario import run


def build_parser(prog: str = "track.py") -> argparse.ArgumentParser:
    p = OneLineParser(
        prog=prog,
        description="Track a joint-space or task-space trajectory with one controller of the "
        "ladder, print a summary and write log.csv, summary.json and plots.",
        argument_default=None,  # (each help text states its default, as sweep.py's do)
    )
    out = add_run_arguments(p)["output"]
    out.add_argument(
        "--out", metavar="DIR", help="output folder (default a new folder under runs/)"
    )
    out.add_argument("--no-plot", action="store_true", help="write no PNG plots")
    out.add_argument("--quiet", action="store_true", help="print nothing but errors")

    viz = p.add_argument_group("browser view (Meshcat)")
    viz.add_argument(
        "--viz",
        action="store_true",
        help="show the run live in a browser: prints the URL to open; at a terminal keeps serving the replay until Ctrl-C",
    )
    viz.add_argument(
        "--html",
        metavar="FILE",
        help="write the run as one self-contained HTML replay (no server, no network); a bare file name goes into the run's output folder, a path stays a path",
    )
    viz.add_argument(
        "--speed", type=float, metavar="X", help="playback speed for --viz, × real time (default 1)"
    )
    viz.add_argument(
        "--zmq-url",
        metavar="URL",
        help="use a running Meshcat server at this ZMQ URL instead of starting one",
    )
    viz.add_argument(
        "--viz-host",
        metavar="ADDR",
        help="address the started server listens on (default 127.0.0.1: this machine only)",
    )
    viz.add_argument(
        "--viz-port",
        type=int,
        metavar="PORT",
        help="first web port to try (default 7000; a busy port moves to the next)",
    )
    return p


def html_path(html: str, out_dir: Path) -> Path:
    """Where ``--html FILE`` writes: a bare file name into the run's folder, a path as given."""
    path = Path(html).expanduser()
    return out_dir / path if path.parent == Path(".") and not html.startswith(".") else path


def check_output_paths(args) -> None:
    """Refuse, before running, outputs that could not be written."""
    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        raise InvalidArgument(f"--out {args.out!r} is a file; give a folder")
    if args.html and Path(args.html).expanduser().parent != Path("."):
        parent = Path(args.html).expanduser().resolve().parent
        if not parent.is_dir():
            raise InvalidArgument(f"--html {args.html!r}: folder {str(parent)!r} does not exist")


class Progress:
    """A one-line progress bar on stderr, only when it is a terminal and the run is long."""

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stderr.isatty()

    def __call__(self, k: int, n: int) -> None:
        if self.enabled and n > 20000:
            width = 30
            done = int(width * k / n)
            sys.stderr.write(f"\r[{'#' * done}{'.' * (width - done)}] {100 * k / n:5.1f} %")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\r" + " " * 45 + "\r")


_IMPORTED = time.perf_counter()


def whole_run_time() -> float:
    """Seconds since this process started [s] (from /proc on Linux; elsewhere since this
    module was imported, which leaves out the interpreter's start and the first imports)."""
    try:
        with open("/proc/self/stat") as f:
            started = int(f.read().rsplit(")", 1)[1].split()[19])  # field 22, in clock ticks
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return uptime - started / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return time.perf_counter() - _IMPORTED


def format_summary(log, setup, out_dir: Path) -> str:
    m = log.metrics()
    s = setup.scenario
    settings = setup.settings
    source = settings.get("controller_source")
    law_text = f"{settings['controller_repr']} [{settings['backend']}]" + (
        f" · your law from {source['spec']}" if source else ""
    )
    lines = [
        f"{setup.robot.name} · {law_text} · {settings['trajectory']} · "
        f"{s.integrator}, dt = {s.dt:g} s, {log.t[-1] if len(log.t) else 0:g} s, "
        f"g {'on' if s.gravity else 'off'}"
    ]
    note = settings.get("backend_note")
    if note and s.backend == "auto":  # the law has a kernel, but it does not run: say why
        lines.append(f"backend: python, as {note}")
    if "task" in m:
        e = m["task"]
        lines.append(
            f"task error  [mm]:  rms {e['rms'] * 1e3:.4g}  max {e['max'] * 1e3:.4g}  "
            f"final {e['final'] * 1e3:.4g}"
        )
    e = m["joint"]
    lines.append(
        f"joint error [rad]: rms {e['rms']:.4g}  max {e['max']:.4g}  final {e['final']:.4g}"
    )
    sim_time = float(log.t[-1]) if len(log.t) else 0.0
    rtf = sim_time / log.wall_time if log.wall_time > 0 else float("inf")
    lines.append(
        f"steps {len(log.t)} · simulation {log.wall_time:.3g} s (real-time factor {rtf:.3g}×) · "
        f"whole run {whole_run_time():.2f} s · "
        f"saturated {m['saturated_time']:g} s"
    )
    lines.append(f"outputs: {out_dir}")
    return "\n".join(lines)


def _browser(args, log, setup, out_dir: Path) -> None:
    if not (args.viz or args.html) or len(log.t) == 0:
        return
    from stack.viz.replay import html_replay, live_view

    if args.html:
        html = html_path(args.html, out_dir)
        html_replay(setup.robot, setup.task, log, html)
        if not args.quiet:
            print(f"html replay: {html}")
    if args.viz:
        live_view(
            setup.robot,
            setup.task,
            log,
            speed=args.speed or 1.0,
            zmq_url=args.zmq_url,
            host=args.viz_host or "127.0.0.1",
            port=args.viz_port,
            out=(lambda *a: None) if args.quiet else print,
        )


def main(argv: list[str] | None = None, prog: str = "track.py") -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    try:
        text = listing(args)
        if text is not None:
            print(text)
            return EXIT_OK
        scenario = scenario_from_args(args)
        if args.speed is not None and not args.speed > 0:
            raise InvalidArgument(f"--speed must be positive, got {args.speed}")
        check_output_paths(args)
    except StackError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    # the plots' process imports matplotlib while this one simulates (see plot_child)
    plots = None if args.no_plot else plot_child.start()
    try:
        try:
            progress = Progress(not args.quiet)
            log, setup = run(scenario, progress=progress)
            progress.close()
        except StackError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        out_dir = Path(args.out) if args.out else default_out_dir(scenario)
        try:
            log.save(out_dir)
            if plots is not None and len(log.t) > 1:
                plots.render(log, out_dir)
        except OSError as exc:
            print(f"{prog}: error: cannot write the outputs to {out_dir}: {exc.strerror}",
                  file=sys.stderr)
            return EXIT_USAGE
    finally:
        if plots is not None:
            plots.cancel()  # stops a child with nothing left to draw (none after a render)
    if not args.quiet:
        for finding in setup.robot.findings:
            print(f"model check: {finding}")
        print(format_summary(log, setup, out_dir))
    try:
        _browser(args, log, setup, out_dir)
    except StackError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if log.diverged:
        print(f"{prog}: {log.divergence_error()}; partial log in {out_dir}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK
