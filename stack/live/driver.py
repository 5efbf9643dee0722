"""A live session paced to the wall clock and shown in a page: :func:`drive`.

Each view frame (``fps`` per wall-clock second): fetch the page's commands and apply them
(:class:`~stack.live.page.Panel`), step the session up to the simulated time the clock asks
for (``speed`` × the wall time spent running, pauses left out), send the arm's configuration,
the end-effector and target markers, the trace (every few frames), the obstacles (after a
move) and the closest pair's witness segment at the shown q
(:class:`~stack.viz.obstacle_view.ObstacleView`), and the readouts as one request (the
window's ``batch``), then sleep to the next frame.

Honest timing (the record :func:`drive` returns, saved as ``summary.json``'s
``interactive``): ``real_time_factor`` = simulated time advanced / wall time spent running;
``late_periods`` = control periods computed more than one frame period (plus one period) after
their wall-clock due time; ``late_frames`` = frames that started more than one frame period
after their schedule; ``command_to_frame`` [s] = for each command, from its arrival at the
server to the end of the first frame sent after it was applied (median and max). When the
loop falls more than :data:`MAX_BEHIND` behind the clock it drops the backlog (the simulated
time then lags the wall clock, which the real-time factor shows) rather than race.
"""

from __future__ import annotations

import time

import numpy as np

from stack.errors import ViewerError
from stack.live.page import Panel

__all__ = ["drive"]

MAX_BEHIND = 0.25  # [s of wall time]: a larger backlog is dropped, not raced through
TRACE_EVERY = 5  # frames between two trace updates
READOUT_EVERY = 5  # frames between two readout updates (6 a second at 30 fps; each one is
# a change of the page's panel, which a software-rendered page pays for in its frame time)
TRACE_POINTS = 600  # the trace keeps the last this many frames' end-effector positions
TRACE_RECENT = 30  # points left to the recent piece when the older one is resent
TRACE_OLD_EVERY = 30  # frames between two resends of the older piece
# meshcat's decorations hidden in a live page: with software rendering (SwiftShader, a
# headless browser) the sky gradient, the grid and the axes triad tripled the page's frame
# time (18 → 56 renders in 2 s) and so its delay in handling the run's frames
LIGHT_PAGE = ("/Background", "/Grid", "/Axes")
CLOSED_GRACE = 2.0  # [s]: the session ends when every page has been gone this long


def drive(session, view, *, speed: float = 1.0, fps: float = 30.0, duration: float | None = None,
          stop_when_closed: bool = True) -> dict:
    """Run ``session`` shown in ``view`` (an :class:`~stack.viz.arm_view.ArmView` on our
    server) until ``duration`` [s of simulated time], the session diverges, every page has
    closed (``stop_when_closed``, once one had opened), the viewer fails (``"viewer"``, its
    message in ``record["viewer_error"]``), or a KeyboardInterrupt (Ctrl-C, SIGTERM), which
    is raised again after the record is complete (``record["stopped_by"]``).
    Returns the record of the module docstring."""
    window = view.viewer.window
    for node in LIGHT_PAGE:  # (the page's Scene folder turns them back on)
        view.viewer[node].set_property("visible", False)
    panel = Panel(session, window)
    panel.build()
    ee_marker = view.marker("ee", 0xD62728, 0.015)
    target_marker = view.marker("target", 0x2CA02C, 0.045, opacity=0.5)
    trace = _Trace()
    scene = None if session.obstacles is None else _Obstacles(view, session.obstacles)
    period = 1.0 / fps
    dt = session.dt
    record = {"speed": speed, "fps": fps, "frames": 0, "late_frames": 0, "late_periods": 0,
              "dropped_time": 0.0, "paused_time": 0.0, "stopped_by": None}
    delays: list[float] = []
    waiting: list[float] = []  # arrival times of the commands applied since the last frame
    start = time.monotonic()
    frame_base = start  # when the current frame was due
    paused_total, paused_since = 0.0, None
    sim_origin = session.t
    seen_page, gone_since = False, None
    interrupt = None
    try:
        while True:
            frame_start = time.monotonic()
            for event, received in panel.poll():
                if received is not None:
                    waiting.append(received)
                if event.kind == "pause" and paused_since is None:
                    paused_since = frame_start
                elif event.kind == "resume" and paused_since is not None:
                    paused_total += frame_start - paused_since
                    paused_since = None
            now = time.monotonic()
            if paused_since is None and session.divergence is None:
                elapsed = now - start - paused_total
                due = sim_origin + elapsed * speed
                if duration is not None:
                    due = min(due, duration)
                backlog = (due - session.t) / speed
                if backlog > MAX_BEHIND:  # drop it: the simulated time lags from here on
                    dropped = backlog - period
                    record["dropped_time"] += dropped
                    sim_origin -= dropped * speed
                    due = sim_origin + elapsed * speed
                k0 = session.k
                session.advance_to(due)
                done = np.arange(k0, session.k) * dt
                late = now - (start + paused_total + (done - sim_origin) / speed)
                record["late_periods"] += int(np.count_nonzero(late > period + dt / speed))
            with window.batch():  # the frame: one request
                _show(view, session, ee_marker, target_marker, trace, record["frames"])
                if scene is not None:
                    scene.show(session.q)
                if record["frames"] % READOUT_EVERY == 0:
                    running = now - start - _paused(paused_total, paused_since, now)
                    panel.refresh(_rtf(session.t, running))
            frame_end = time.monotonic()
            wall_now = time.time()
            delays.extend(wall_now - r for r in waiting)
            waiting.clear()
            record["frames"] += 1
            if session.divergence is not None:
                record["stopped_by"] = "divergence"
                break
            if duration is not None and session.t >= duration - 1e-9:
                record["stopped_by"] = "duration"
                break
            if stop_when_closed:
                pages = window.browsers()
                if pages:
                    seen_page, gone_since = True, None
                elif seen_page:
                    gone_since = gone_since or frame_end
                    if frame_end - gone_since >= CLOSED_GRACE:
                        record["stopped_by"] = "page closed"
                        break
            frame_base += period
            wait = frame_base - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            elif -wait > period:  # this frame ran late: count it, schedule from now
                record["late_frames"] += 1
                frame_base = time.monotonic()
    except KeyboardInterrupt as exc:
        interrupt = exc
        record["stopped_by"] = "signal"
    except ViewerError as exc:  # the server or its connection went away: keep the session
        record["stopped_by"] = "viewer"
        record["viewer_error"] = str(exc)
    end = time.monotonic()
    run_wall = end - start - _paused(paused_total, paused_since, end)
    record["paused_time"] = _paused(paused_total, paused_since, end)
    record["wall_time"] = end - start
    record["simulated_time"] = session.t
    record["real_time_factor"] = _rtf(session.t, run_wall)
    record["command_to_frame"] = ({"count": len(delays), "median": float(np.median(delays)),
                                   "max": float(np.max(delays))} if delays else
                                  {"count": 0, "median": None, "max": None})
    if interrupt is not None:
        raise _Stopped(record) from interrupt
    return record


class _Stopped(KeyboardInterrupt):
    """A signal ended the session; ``record`` is its complete record."""

    def __init__(self, record: dict):
        super().__init__()
        self.record = record


def _paused(total: float, since: float | None, now: float) -> float:
    return total + (now - since if since is not None else 0.0)


def _rtf(simulated: float, wall: float) -> float:
    return float(simulated / wall) if wall > 0 else 0.0


def _show(view, session, ee_marker, target_marker, trace, frame: int) -> None:
    """The arm at the session's state, its markers and (every few frames) its trace."""
    view.display(session.q)
    ee = session.ee_position
    ee_marker.place(ee)
    target_marker.place(session.target_world)
    trace.add(ee)
    trace.send(view, frame)


class _Obstacles:
    """The live obstacles in the view: moved when the session moved them, and the witness
    segment of the closest pair at the shown q."""

    def __init__(self, view, obstacles):
        from stack.viz.obstacle_view import ObstacleView

        c = obstacles.collision
        self.obstacles, self.version = obstacles, obstacles.version
        self.view = ObstacleView(view.viewer, c.obstacles, c.margin, view.scale, view.root)

    def show(self, q) -> None:
        if self.obstacles.version != self.version:
            self.version = self.obstacles.version
            self.view.place(self.obstacles.positions)
        d, _, pa, pb = self.obstacles.closest(q)
        self.view.show_closest(pa, pb, d)


class _Trace:
    """The end effector's last TRACE_POINTS positions, drawn in two pieces: the older one
    resent every TRACE_OLD_EVERY frames, the recent one (everything after it) every
    TRACE_EVERY frames. Each resend replaces an object, and three.js frees a shader program
    with the last material that uses it, so a single trace recompiled its programs at every
    resend (a third of the page's frame time with software rendering); the other piece keeps
    them."""

    def __init__(self):
        self.points: list[np.ndarray] = []
        self.old = 0  # how many of ``points`` the older piece drew when last sent

    def add(self, point: np.ndarray) -> None:
        self.points.append(point)
        extra = len(self.points) - TRACE_POINTS
        if extra > 0:
            del self.points[:extra]
            self.old = max(0, self.old - extra)

    def send(self, view, frame: int) -> None:
        points = self.points
        if frame % TRACE_OLD_EVERY == 0 and len(points) > TRACE_RECENT + 1:
            self.old = len(points) - TRACE_RECENT
            view.set_trace(np.array(points[:self.old]), part="_old")
        if frame % TRACE_EVERY == 0 and len(points) > 1:  # (from the older piece's last point)
            view.set_trace(np.array(points[max(0, self.old - 1):]), part="_recent")
