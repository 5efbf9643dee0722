"""The main job of ``scripts/track.py``: one run, its summary, its files and its views.

Exit status: 0 on success, 2 for a user's mistake or an environment fault (one line on stderr
naming the problem and the valid choices, no traceback), 1 when the run diverges (time and
cause printed, the partial log saved), 130 / 143 when SIGINT / SIGTERM stops it (the partial
log saved, its summary.json marked interrupted). An --out folder that holds a run, or an
existing --html file, is refused unless --overwrite is given.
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
from stack.cli.console import one_line_warnings
from stack.collision.report import collision_lines
from stack.errors import InvalidArgument, RunInterrupted, StackError
from stack.output import interrupts
from stack.output.atomic import probe_writable
from stack.output.journal import journal_for
from stack.output.run_files import clear_run, earlier_run
from stack.scenario import build, simulate_setup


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
    out.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the run already in --out (its log, summary and plots) and an existing "
        "--html file; without it they are refused",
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
        "--interactive",
        action="store_true",
        help="drive the arm from a browser page in real time: sliders for the target and the "
        "gains, push, pause/resume and reset buttons, live readouts; prints the URL; runs "
        "until Ctrl-C, the page closing, or --duration when given (without a terminal: "
        "--duration, default 30 s); then saves the session like any run",
    )
    viz.add_argument(
        "--push-force",
        type=float,
        nargs=3,
        metavar=("FX", "FY", "FZ"),
        help="--interactive's push at the end effector, world frame [N], for 0.1 s (default a "
        "fifth of the arm's weight, downwards)",
    )
    viz.add_argument(
        "--html",
        metavar="FILE",
        help="write the run as one self-contained HTML replay (no server, no network); a bare file name goes into the run's output folder, a path stays a path",
    )
    viz.add_argument(
        "--speed", type=float, metavar="X",
        help="playback speed for --viz, and the pace of --interactive, × real time (default 1)"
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


def _bare(html: str) -> bool:
    return Path(html).parent == Path(".") and not html.startswith(".")


def html_path(html: str, out_dir: Path) -> Path:
    """Where ``--html FILE`` writes: a bare file name into the run's folder, a path as given."""
    return out_dir / html if _bare(html) else Path(html).expanduser()


def check_output_paths(args) -> None:
    """Refuse, before running, outputs that could not be written or would replace an earlier
    run's without --overwrite."""
    if args.out:
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise InvalidArgument(f"--out {args.out!r} is a file; give a folder")
        found = earlier_run(out) if out.is_dir() else []
        if found and not args.overwrite:
            raise InvalidArgument(
                f"--out {args.out!r} already holds a run ({', '.join(found)}); give a new "
                "folder, or --overwrite to replace it"
            )
    if args.html:
        html = Path(args.html).expanduser()
        if args.html.endswith(("/", os.sep)) or (not _bare(args.html) and html.is_dir()):
            raise InvalidArgument(f"--html {args.html!r} is a folder; give a file name")
        if html.parent != Path("."):
            parent = html.resolve().parent
            if not parent.is_dir():
                raise InvalidArgument(
                    f"--html {args.html!r}: folder {str(parent)!r} does not exist")
        if args.out or not _bare(args.html):  # (a bare name in a new runs/ folder is new)
            target = html_path(args.html, Path(args.out or "."))
            if target.is_dir():
                raise InvalidArgument(f"--html {args.html!r} is a folder; give a file name")
            if target.exists() and not args.overwrite:
                raise InvalidArgument(
                    f"--html {str(target)!r} already exists; give a new name, or --overwrite "
                    "to replace it"
                )
    _probe("--out", Path(args.out or "runs") / "log.csv")
    if args.html and not _bare(args.html):
        _probe("--html", Path(args.html))


def _probe(flag: str, path: Path) -> None:
    try:
        probe_writable(path)
    except OSError as exc:
        raise InvalidArgument(
            f"{flag}: cannot write in {exc.filename or str(path.parent)!r}: {_reason(exc)}"
        ) from None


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
    lines += limit_lines(m.get("limits") or {})
    lines += collision_lines(m.get("collision"))
    lines.append(f"outputs: {out_dir}")
    return "\n".join(lines)


def limit_lines(limits: dict) -> list[str]:
    """One line per kind of state limit the plant left (summary.json metrics.limits): the
    joint that went farthest beyond it, when it first left it, by how much and for how
    long."""
    lines = []
    for kind, unit in (("position", "rad"), ("velocity", "rad/s")):
        worst = limits.get(kind, {}).get("worst")
        if worst is None:
            continue
        others = len(limits[kind]["joints"]) - 1
        lines.append(
            f"{kind} limit left: {worst['joint']} from t = {worst['time']:.6g} s, by up to "
            f"{worst['max_excess']:.3g} {unit} over {worst['time_beyond']:.3g} s"
            + (f" ({others} other joint{'s' if others > 1 else ''} beyond it too)"
               if others else ""))
    return lines


def _browser(args, log, setup, out_dir: Path) -> None:
    if not (args.viz or args.html) or len(log.t) == 0:
        return
    from stack.viz.replay import html_replay, live_view

    if args.html:
        html = html_path(args.html, out_dir)
        html_replay(setup.robot, setup.task, log, html,
                    collision=getattr(setup.plant, "collision", None))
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
            collision=getattr(setup.plant, "collision", None),
        )


def main(argv: list[str] | None = None, prog: str = "track.py", plots=None) -> int:
    """Run ``track.py``; ``plots`` is a plotting child forked already
    (:func:`stack.cli.plot_child.start_early`), used if the run draws plots and stopped
    otherwise."""
    outputs: dict = {}  # "dir": where the outputs went, once written
    with interrupts.handled(), one_line_warnings(prog):
        try:
            return _main(argv, prog, outputs, plots)
        except KeyboardInterrupt as exc:  # before the run, or after its outputs were written
            where = (f"after the run; outputs in {outputs['dir']}" if "dir" in outputs
                     else "before the run started; nothing written")
            print(f"{prog}: interrupted ({interrupts.signal_name(exc)}) {where}",
                  file=sys.stderr)
            return interrupts.exit_status(exc)
        except BrokenPipeError:  # the reader of stdout went away (track.py | head)
            interrupts.quiet_broken_pipe()
            return EXIT_OK
        finally:
            if plots is not None:
                plots.cancel()  # (nothing happens after a render)


def _main(argv, prog: str, outputs: dict, early=None) -> int:
    parser = build_parser(prog)
    try:
        args = parser.parse_args(argv)
    except SystemExit:
        if early is not None:
            early.cancel()
        raise
    try:
        text = listing(args)
        if text is not None:
            print(text)
            return EXIT_OK
        scenario = scenario_from_args(args)
        if args.speed is not None and not args.speed > 0:
            raise InvalidArgument(f"--speed must be positive, got {args.speed}")
        _check_interactive(args)
        check_output_paths(args)
    except StackError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    out_dir = Path(args.out) if args.out else default_out_dir(scenario)
    if args.interactive:
        from stack.cli.live import run_interactive

        def write(log, folder):
            plots = None if args.no_plot else plot_child.start()
            try:
                _write_outputs(log, folder, args.overwrite, plots)
            finally:
                if plots is not None:
                    plots.cancel()
            outputs["dir"] = folder

        def browser_outputs(log, setup, folder):
            if args.html:
                _browser(args, log, setup, folder)

        return run_interactive(prog, args, scenario, out_dir, write, browser_outputs,
                               given_duration=args.duration is not None)
    # the plots' process imports matplotlib while this one simulates (see plot_child)
    if args.no_plot and early is not None:
        early.cancel()
    plots = None if args.no_plot else (early or plot_child.start())
    journal = None  # a law that may abort the process: its rows on disk as it runs
    try:
        try:
            progress = Progress(not args.quiet)
            try:
                setup = build(scenario)
                if args.html or args.viz:  # its meshes are read now: a bad one stops us here
                    _ = setup.robot.visual_model
                journal = journal_for(setup, out_dir)
                log = simulate_setup(setup, progress=progress, journal=journal)
            finally:
                progress.close()
        except StackError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        except RunInterrupted as stop:
            return _save_interrupted(prog, stop, out_dir, args.overwrite)
        try:
            with interrupts.deferred():
                _write_outputs(log, out_dir, args.overwrite, plots)
        except OSError as exc:
            print(f"{prog}: error: {_cannot_write(out_dir, exc)}", file=sys.stderr)
            return EXIT_USAGE
        outputs["dir"] = out_dir
    finally:
        if journal is not None:  # the run's own files are written (or it failed in Python)
            journal.close()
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
    except OSError as exc:
        print(f"{prog}: error: cannot write --html {args.html!r}: {_reason(exc)}",
              file=sys.stderr)
        return EXIT_USAGE
    if log.diverged:
        print(f"{prog}: {log.divergence_error()}; partial log in {out_dir}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


def _check_interactive(args) -> None:
    if args.push_force is not None and not args.interactive:
        raise InvalidArgument("--push-force is the push of --interactive; add --interactive")
    if not args.interactive:
        return
    if args.viz:
        raise InvalidArgument("--interactive shows the run live already; drop --viz")
    if args.zmq_url:
        raise InvalidArgument("--interactive starts its own server (its page sends the "
                              "controls back); drop --zmq-url")


def _write_outputs(log, out_dir: Path, overwrite: bool, plots=None) -> None:
    if overwrite:
        clear_run(out_dir)  # (only a run's own files: no stale plot beside the new log)
    log.save(out_dir)
    if plots is not None and len(log.t) > 1:
        plots.render(log, out_dir)


def _save_interrupted(prog: str, stop: RunInterrupted, out_dir: Path, overwrite: bool) -> int:
    """Save the steps done by a run that SIGINT or SIGTERM stopped; one line; 130 or 143."""
    log = stop.log
    log.interrupted = dict(log.interrupted or {}, signal=interrupts.signal_name(stop))
    reached, duration = log.interrupted.get("time", 0.0), log.interrupted.get("duration", 0.0)
    try:
        with interrupts.deferred():  # a second Ctrl-C does not cut the save
            _write_outputs(log, out_dir, overwrite)
        where = f"partial log in {out_dir}"
    except OSError as exc:
        where = f"the partial log could not be saved: {_cannot_write(out_dir, exc)}"
    except KeyboardInterrupt:
        where = f"partial log in {out_dir}"  # (raised once the save was done)
    print(f"{prog}: interrupted ({log.interrupted['signal']}) at t = {reached:.6g} s of "
          f"{duration:.6g} s; {where}", file=sys.stderr)
    return interrupts.exit_status(stop)


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _cannot_write(out_dir: Path, exc: OSError) -> str:
    return f"cannot write the outputs to {out_dir}: {_reason(exc)}"
