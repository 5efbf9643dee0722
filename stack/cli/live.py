"""``track.py --interactive``: the arm driven from a browser page, in real time.

Builds the run as ``track.py`` does (every run flag applies), starts a loopback Meshcat server,
prints the page's URL and drives the session (:func:`stack.live.driver.drive`) until Ctrl-C,
SIGTERM, the last page closing, or ``--duration`` [s of simulated time] — which applies only
when it is given, or when standard input is not a terminal (then its default, 30 s). The
whole session is then saved like any run (log.csv, log.npz, summary.json with its
``interactive`` record, plots; ``--html`` writes its replay). Exit status: 0 when the session
ends by Ctrl-C, its duration or the page closing; 143 after SIGTERM (saved first); 1 when it
diverges; 2 for a user's mistake, or when the viewer fails mid-session (the session so far is
saved first).
"""

from __future__ import annotations

import sys
from pathlib import Path

from stack.cli.args import EXIT_DIVERGED, EXIT_OK, EXIT_USAGE
from stack.errors import StackError
from stack.output import interrupts

START_DURATION = 2.0  # [s]: build() samples the run's fixed reference over this, not used


def run_interactive(prog: str, args, scenario, out_dir: Path, write_outputs, browser_outputs,
                    given_duration: bool) -> int:
    """The interactive session of ``track.py`` (see the module docstring)."""
    from stack.live.driver import _Stopped, drive
    from stack.live.session import LiveSession
    from stack.scenario import build
    from stack.viz.arm_view import ArmView
    from stack.viz.server import start_server

    say = (lambda *a: None) if args.quiet else print
    at_terminal = sys.stdin is not None and sys.stdin.isatty()
    duration = scenario.duration if (given_duration or not at_terminal) else None
    try:
        setup = build(scenario.replace(duration=min(scenario.duration, START_DURATION)))
        setup.settings["duration"] = duration
        _ = setup.robot.visual_model  # a bad mesh stops us here, before the server starts
        session = LiveSession(setup, push_force=args.push_force,
                              q0=None if scenario.q0 is None else setup.q0)
    except StackError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    record, signal_exc = None, None
    try:
        server = start_server(host=args.viz_host or "127.0.0.1", port=args.viz_port)
    except StackError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    with server:
        try:
            view = ArmView(setup.robot, server)
            lo, hi = session.target_range()
            if session.space == "task":  # the view frames the targets the sliders can reach
                view.frame(session.task.world_points(box_corners(lo, hi)))
        except StackError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        say(f"interactive: open {server.web_url} in a browser; "
            + ("Ctrl-C to stop" if duration is None else f"runs {duration:g} s (or Ctrl-C)"))
        sys.stdout.flush()
        try:
            record = drive(session, view, speed=args.speed or 1.0, duration=duration)
        except _Stopped as stop:
            record, signal_exc = stop.record, stop.__cause__
        view.close()
    if not session.steps:  # stopped before its first control period: there is nothing to save
        print(f"{prog}: the session ended before its first step ({record['stopped_by']}); "
              "nothing saved", file=sys.stderr)
        return interrupts.exit_status(signal_exc) if signal_exc is not None else EXIT_OK
    log = session.log(record)
    log.wall_time = record["wall_time"]
    if signal_exc is not None:
        log.extra_summary["interactive"]["signal"] = interrupts.signal_name(signal_exc)
    try:
        with interrupts.deferred():
            write_outputs(log, out_dir)
            browser_outputs(log, setup, out_dir)
    except OSError as exc:
        print(f"{prog}: error: cannot write the outputs to {out_dir}: {exc.strerror or exc}",
              file=sys.stderr)
        return EXIT_USAGE
    say(f"interactive: {log.t[-1]:.3g} s simulated in {record['wall_time']:.3g} s "
        f"(real-time factor {record['real_time_factor']:.3f}, {record['late_periods']} late "
        f"control periods, {record['late_frames']} late frames); "
        f"{len(session.events)} commands; ended by {record['stopped_by']}; outputs: {out_dir}")
    if log.diverged:
        print(f"{prog}: {log.divergence_error()}; log in {out_dir}", file=sys.stderr)
        return EXIT_DIVERGED
    if record["stopped_by"] == "viewer":
        print(f"{prog}: error: the viewer failed ({record['viewer_error']}); the session so far "
              f"is saved in {out_dir}", file=sys.stderr)
        return EXIT_USAGE
    if signal_exc is not None and interrupts.was_terminated(signal_exc):
        return interrupts.exit_status(signal_exc)
    return EXIT_OK


def box_corners(lo, hi):
    """The 2^m corners of the box [lo, hi] (m task coordinates)."""
    import itertools

    import numpy as np

    return np.array([[h if bit else l_ for bit, l_, h in zip(bits, lo, hi)]
                     for bits in itertools.product((0, 1), repeat=len(lo))])
