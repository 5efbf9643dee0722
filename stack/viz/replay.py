"""A run shown in the browser: the live Meshcat view and the offline HTML replay of a RunLog.

Task coordinates are mapped to world points with the task space's rows: x_world = Sᵀx (for
the planar arms the report's (X, Y) is world (X, 0, Y); for 3-D position S = I).
"""

from __future__ import annotations

import sys
import time
from contextlib import nullcontext

import numpy as np

from stack.output.log import RunLog


def world_points(task, x: np.ndarray | None) -> np.ndarray | None:
    """(K, m) task positions → (K, 3) world points [m]."""
    if x is None or task is None:
        return None
    return task.world_points(x)


def live_view(robot, task, log: RunLog, *, speed: float = 1.0, zmq_url: str | None = None,
              host: str = "127.0.0.1", port: int | None = None, interactive: bool | None = None,
              out=print, collision=None) -> None:
    """Show the run in a Meshcat page: the arm, the desired path and the end effector's trace,
    and with ``collision`` (the run's) its obstacles and the closest pair's witness segment
    (:mod:`stack.viz.obstacle_view`), in the playback and in the recorded replay alike.

    Starts a server listening on ``host`` (loopback by default; or connects to ``zmq_url``),
    prints the URL to open, plays the motion at ``speed`` × real time, then records the replay
    as a Meshcat animation. ``interactive`` (default: standard input is a terminal) keeps
    serving the replay until Ctrl-C; otherwise it returns after playing. A server it started
    is stopped in every case (also at exit and when this process is killed).
    """
    from stack.viz.arm_view import ArmView
    from stack.viz.server import start_server
    from stack.viz.window import connect

    if interactive is None:
        interactive = sys.stdin is not None and sys.stdin.isatty()
    server_cm = nullcontext(None) if zmq_url else start_server(host=host, port=port)
    with server_cm as server:
        viewer = connect(zmq_url) if zmq_url else server
        if server is not None:
            out(f"meshcat: open {server.web_url} in a browser")
        view = ArmView(robot, viewer)
        ref = world_points(task, log.x_ref)
        if ref is not None:
            view.set_desired_path(ref)
        view.frame(ref)
        view.display(log.q[0])
        on_frame, decorate = None, None
        if collision is not None:
            from stack.viz.obstacle_view import draw_obstacles

            shown, decorate = draw_obstacles(view, collision, log.t, log.q)
            own = collision.detached()

            def on_frame(i):
                d, _, pa, pb = own.closest(log.q[i])
                shown.show_closest(pa, pb, d)
        if interactive:
            view.wait_for_browser(timeout=60.0)
        duration = float(log.t[-1] - log.t[0])
        out(f"meshcat: playing {duration:g} s of run at {speed:g}× real time "
            f"({duration / speed:.3g} s)")
        bar = ProgressLine() if sys.stderr.isatty() else None
        view.play(log.t, log.q, speed=speed, progress=bar, on_frame=on_frame)
        if bar is not None:
            bar.close()
        view.record_animation(log.t, log.q, decorate=decorate)
        if interactive:
            out("meshcat: the replay is in the page's Animations controls; Ctrl-C to stop")
            try:
                while True:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                pass
        view.close()


class ProgressLine:
    """``[#####.....] 12.3 / 30 s`` on standard error while a replay plays (at a terminal)."""

    def __call__(self, shown: float, total: float) -> None:
        width = 30
        done = int(width * shown / total) if total > 0 else width
        sys.stderr.write(f"\r[{'#' * done}{'.' * (width - done)}] {shown:.1f} / {total:g} s")
        sys.stderr.flush()

    def close(self) -> None:
        sys.stderr.write("\r" + " " * 50 + "\r")
        sys.stderr.flush()


def html_replay(robot, task, log: RunLog, path, collision=None) -> None:
    """Write the run as one self-contained HTML file (no server, no network); with
    ``collision`` its obstacles (where the log's ``obstacle_position`` put them, if it has
    them) and the closest pair's witness segment."""
    from stack.viz.html_page import write_html

    positions = (log.extra or {}).get("obstacle_position") if collision is not None else None
    write_html(robot, log.t, log.q, path, x_ref_world=world_points(task, log.x_ref),
               trace_world=world_points(task, log.x), collision=collision,
               obstacle_positions=positions)
