"""``track.py --interactive`` driven from a real page: Debian's Chromium, headless, by Playwright.

One session of the shipped 2-link arm (task space, operational-space law) runs as a
subprocess for the module; the tests move its controls the way a user's drag or click does
(dat.GUI's ``setValue`` fires the slider's ``onChange``; ``fire`` is a button's click) and
read the page's scene: the end-effector marker ``/meshcat/arm_ee`` (placed at the end-effector
frame of the simulated state each frame) in three.js's y-up world, where the planar arm's task
point (X, Y) is world (X, 0, Y), i.e. three.js (X, Y, 0). The session is then stopped by
SIGINT and its saved log is checked: the gain the log records, the push force, the pause.
Two more sessions end by SIGTERM and by the page closing; each leaves no process or port.

Needs ``/usr/bin/chromium`` and ``playwright`` (``.ci/install-browser``), as test_browser.py.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import default_sigint

from stack.viz.server import _pid_alive, listening_sockets
from tests.test_browser import browser  # noqa: F401 (the fixture: a headless Chromium)

ROOT = Path(__file__).resolve().parents[1]
TRACK = ROOT / "scripts" / "track.py"
MM = 1e-3

JS_EE = """() => {
  viewer.scene.updateMatrixWorld(true);
  const n = viewer.scene_tree.children['meshcat'].children['arm_ee'];
  return n ? Array.from(n.object.matrixWorld.elements).slice(12, 15) : null;
}"""
JS_ARM = """() => {
  viewer.scene.updateMatrixWorld(true);
  const out = [];
  viewer.scene_tree.children['meshcat'].children['arm'].object.traverse(
    o => out.push(...o.matrixWorld.elements));
  return out;
}"""


def children_of(pid: int) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry))
    return found


class Session:
    """``track.py --interactive`` in a subprocess, its page URL and its server's process."""

    def __init__(self, out: Path, *extra: str):
        self.out = out
        cmd = [sys.executable, str(TRACK), "--interactive", "--duration", "300", "--out",
               str(out), "--no-plot", *extra]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, cwd=ROOT,
                                     preexec_fn=default_sigint)  # (stop() sends SIGINT)
        line = self.proc.stdout.readline()
        found = re.search(r"(http://\S+)", line)
        if not found:
            self.proc.kill()
            raise AssertionError(f"no URL printed: {line!r} {self.proc.stderr.read()!r}")
        self.url = found.group(1)
        self.port = int(re.search(r":(\d+)/", self.url).group(1))
        self.server = children_of(self.proc.pid)  # the Meshcat server's process

    def stop(self, sig=signal.SIGINT, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.proc.wait(timeout)

    def summary(self) -> dict:
        return json.loads((self.out / "summary.json").read_text())

    def log(self) -> dict:
        with np.load(self.out / "log.npz") as data:
            return {k: data[k] for k in data.files}


def open_page(context, url):
    page = context.new_page()
    requests = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(url)
    page.wait_for_function("() => window.viewer && viewer.gui_controllers && "
                           "viewer.gui_controllers['time [s]']", timeout=60_000)
    return page, requests


def clock_of(page) -> float:
    """The page's readout of the run's simulated time [s] (to 0.01 s)."""
    return page.evaluate("() => viewer.gui_controllers['time [s]'].getValue()")


def ee_of(page) -> np.ndarray:
    x, y, z = page.evaluate(JS_EE)
    return np.array([x, y, z])  # three.js (X, Y, 0) for the planar arm's task point (X, Y)


def wait_until(check, timeout: float, period: float = 0.05):
    deadline = time.monotonic() + timeout
    while True:
        value = check()
        if value or time.monotonic() > deadline:
            return value
        time.sleep(period)


def left_behind(session: Session) -> tuple[list[int], list]:
    alive = [p for p in [session.proc.pid, *session.server] if _pid_alive(p)]
    ports = [s for s in listening_sockets() if s[1] == session.port]
    return alive, ports


@pytest.fixture(scope="module")
def live(browser, tmp_path_factory):  # noqa: F811
    """One session with a page on it; yields (session, page, requests, marks)."""
    session = Session(tmp_path_factory.mktemp("interactive") / "run")
    page, requests = open_page(browser, session.url)
    marks: dict = {}
    try:
        yield session, page, requests, marks
    finally:
        page.close()
        session.stop()


# ----------------------------------------------------------------- while it runs
def test_the_page_has_the_controls_and_loads_nothing_from_the_network(live):
    session, page, requests, _ = live
    names = page.evaluate("() => Object.keys(viewer.gui_controllers)")
    for name in ("target X [m]", "target Y [m]", "kp", "kd", "push", "pause / resume", "reset",
                 "error [mm]", "saturated joints", "real-time factor", "frame the arm"):
        assert name in names
    origin = f"http://127.0.0.1:{session.port}/"
    assert requests and all(u.startswith((origin, "data:", "blob:")) for u in requests), requests
    # the server listens on loopback only
    assert session.server and all(host == "127.0.0.1"
                                  for host, _ in listening_sockets(session.server[0]))


JS_PAGE = """() => {
  const root = viewer.scene_tree.children, meshcat = root['meshcat'].children;
  const hidden = ['Background', 'Grid', 'Axes'].map(n => root[n].object.visible === false);
  const marker = meshcat['arm_target'].children['<object>'].object;
  const centre = marker.getWorldPosition(marker.position.clone());
  const distance = viewer.camera.position.distanceTo(centre);
  const h = viewer.renderer.domElement.height;
  const px = marker.geometry.parameters.radius * (h / 2) /
             (distance * Math.tan(viewer.camera.fov * Math.PI / 360));
  return {hidden: hidden, marker_px: px,
          pieces: ['arm_ee_trace_recent', 'arm_ee_trace_old'].map(n => n in meshcat)};
}"""


def test_the_page_is_light_and_its_marker_visible(live):
    """The live page hides meshcat's sky, grid and axes (software rendering: the page's frame
    time), draws the trace in two pieces, and its target marker is several pixels across."""
    _, page, _, _ = live
    assert wait_until(lambda: all(page.evaluate(JS_PAGE)["pieces"]), timeout=5.0)
    out = page.evaluate(JS_PAGE)
    assert out["hidden"] == [True, True, True]
    assert out["marker_px"] >= 5.0, out


def test_a_target_slider_moves_the_end_effector_there_within_3_s(live):
    _, page, _, marks = live
    start = ee_of(page)
    assert np.allclose(start[:2], [0.7399237, -0.2500258], atol=MM)  # at home's end effector
    target_x = 0.85
    t0 = time.monotonic()
    page.evaluate(f"() => viewer.gui_controllers['target X [m]'].setValue({target_x})")
    reached = wait_until(lambda: np.linalg.norm(ee_of(page)[:2] - [target_x, start[1]]) < MM,
                         timeout=3.0)
    took = time.monotonic() - t0
    assert reached, f"end effector at {ee_of(page)} after {took:.2f} s, target ({target_x}, " \
                    f"{start[1]})"
    marks["target"] = (target_x, float(start[1]))
    # the readout shows the live tracking error [mm], small once there
    assert wait_until(lambda: page.evaluate(
        "() => viewer.gui_controllers['error [mm]'].getValue()") < 1.0, timeout=3.0)


def test_a_gain_slider_and_the_push_button(live):
    _, page, _, marks = live
    page.evaluate("() => viewer.gui_controllers['kp'].setValue(9)")
    time.sleep(0.5)
    page.evaluate("() => viewer.gui_controllers['push'].fire()")
    # (the waits are generous: a slow host draws the software-rendered page late, and they
    # end as soon as the page shows it)
    moved = wait_until(lambda: np.linalg.norm(ee_of(page)[:2] - marks["target"]) > 5 * MM,
                       timeout=10.0)
    assert moved, "the push did not move the end effector"
    back = wait_until(lambda: np.linalg.norm(ee_of(page)[:2] - marks["target"]) < MM,
                      timeout=20.0)
    assert back, f"the arm did not return to the target: {ee_of(page)}"
    rest = clock_of(page) + 1.0  # at rest on the target for 1 s of the run (the log's check)
    assert wait_until(lambda: clock_of(page) >= rest, timeout=20.0)


def test_pause_holds_the_configuration(live):
    _, page, _, marks = live
    page.evaluate("() => viewer.gui_controllers['target Y [m]'].setValue(-0.15)")
    time.sleep(0.3)  # moving now
    page.evaluate("() => viewer.gui_controllers['pause / resume'].fire()")

    def clock_still() -> bool:  # the run's time, shown with its frames, stopped for 0.3 s
        before = clock_of(page)
        time.sleep(0.3)
        return clock_of(page) == before

    # the pause reached the run and its last frame was drawn (at once on a quick host; the
    # clock never stops if the pause does not work)
    assert wait_until(clock_still, timeout=10.0), "the run's time did not stop"
    first, t_first = np.array(page.evaluate(JS_ARM)), clock_of(page)
    time.sleep(1.0)
    second = np.array(page.evaluate(JS_ARM))
    assert np.array_equal(first, second) and clock_of(page) == t_first, \
        "the arm moved while paused"
    page.evaluate("() => viewer.gui_controllers['pause / resume'].fire()")
    moving = wait_until(lambda: not np.array_equal(np.array(page.evaluate(JS_ARM)), second),
                        timeout=10.0)
    assert moving, "the arm did not move again after resume"
    marks["paused"] = True


# ----------------------------------------------------------------- what it saved
def test_sigint_saves_the_session_with_its_commands(live):
    session, _, _, marks = live
    assert marks.get("paused"), "runs after the tests above"
    assert session.stop(signal.SIGINT) == 0
    summary, log = session.summary(), session.log()
    record = summary["interactive"]
    assert record["stopped_by"] == "signal" and record["signal"] == "SIGINT"
    events = {e["kind"]: e for e in record["events"]}
    assert {"target", "gain", "push", "pause", "resume"} <= set(events)
    t, dt = log["t"], float(log["dt"])
    # the gain the log records changes at the step of the command, and not before
    k = int(np.searchsorted(t, events["gain"]["t"] - 1e-9))
    assert np.all(log["kp"][:k] == 4.0) and np.all(log["kp"][k:] == 9.0)
    # the push: the stated force [N] for 0.1 s, from the step of the command
    force = np.array(record["push_force"])
    pushed = np.flatnonzero(np.any(log["f_ext"] != 0, axis=1))
    assert len(pushed) == round(record["push_duration"] / dt)
    assert np.allclose(log["f_ext"][pushed], force)
    assert abs(t[pushed[0]] - events["push"]["t"]) < 1e-9
    # the pause: the simulated time stood still (consecutive rows, one step apart)
    assert np.allclose(np.diff(t), dt)
    assert record["paused_time"] > 0.9
    # the arm went back to the target after the push (before the next target move)
    moved_again = [e["t"] for e in record["events"] if e["kind"] == "target"][-1]
    later = (t > moved_again - 0.5) & (t < moved_again)  # (the push test waited 1 s there)
    task = log["x"][later] - np.array(marks["target"])
    assert later.any() and np.max(np.linalg.norm(task, axis=1)) < MM
    alive, ports = left_behind(session)
    assert not alive and not ports, (alive, ports)


def test_sigterm_ends_a_session_saved_with_nothing_left(browser, tmp_path):  # noqa: F811
    session = Session(tmp_path / "run")
    page, _ = open_page(browser, session.url)
    try:
        time.sleep(1.0)
        assert session.stop(signal.SIGTERM) == 143
    finally:
        page.close()
    assert session.summary()["interactive"]["signal"] == "SIGTERM"
    assert wait_until(lambda: left_behind(session) == ([], []), timeout=5.0), \
        left_behind(session)


def test_closing_the_page_ends_the_session(browser, tmp_path):  # noqa: F811
    session = Session(tmp_path / "run")
    page, _ = open_page(browser, session.url)
    time.sleep(1.0)
    page.close()
    try:
        assert session.proc.wait(20) == 0
    finally:
        session.stop()
    assert session.summary()["interactive"]["stopped_by"] == "page closed"
    assert wait_until(lambda: left_behind(session) == ([], []), timeout=5.0), \
        left_behind(session)


JS_NODE = """(name) => {
  viewer.scene.updateMatrixWorld(true);
  let n = viewer.scene_tree;
  for (const part of name.split('/')) n = n && n.children[part];
  return n ? Array.from(n.object.matrixWorld.elements) : null;
}"""


def test_an_obstacle_slider_moves_it_in_the_page_and_the_run(browser, tmp_path):  # noqa: F811
    """obstacle-2dof: the sphere's z slider moves its node (three.js (x, z, −y)) and the run's
    logged obstacle_position and d_min from the command's step; the segment is drawn."""
    session = Session(tmp_path / "run", "--preset", "obstacle-2dof")
    page, _ = open_page(browser, session.url)
    try:
        ball = "meshcat/obstacles/sphere_1"
        start = np.array(page.evaluate(JS_NODE, ball)).reshape(4, 4).T
        assert np.allclose(start[:3, 3], [0.7, 0.4, 0.0], atol=1e-12)  # world (0.7, 0, 0.4)
        assert page.evaluate("() => viewer.gui_controllers['closest [mm]'] !== undefined")
        page.evaluate("() => viewer.gui_controllers['sphere_1 z [m]'].setValue(0.6)")
        # (10 s: a cold software-rendered page can take seconds over its first frames)
        moved = wait_until(lambda: abs(np.array(page.evaluate(JS_NODE, ball))[13] - 0.6) < 1e-9,
                           timeout=10.0)
        assert moved, f"the sphere's node is at {page.evaluate(JS_NODE, ball)[12:15]}"
        segments = [page.evaluate(JS_NODE, f"meshcat/arm_closest/{k}") for k in ("clear",
                                                                                "below")]
        lengths = [np.linalg.norm(np.array(m).reshape(4, 4).T[:3, 1]) for m in segments]
        assert max(lengths) > 1e-3 and min(lengths) < 1e-5  # one shown, the other shrunk
    finally:
        page.close()
        assert session.stop(signal.SIGINT) == 0
    summary, log = session.summary(), session.log()
    (event,) = [e for e in summary["interactive"]["events"] if e["kind"] == "obstacle"]
    assert event["accepted"] and event["value"] == [0.7, 0.0, 0.6]
    k = int(np.searchsorted(log["t"], event["t"] - 1e-9))
    assert np.all(log["obstacle_position"][:k] == [0.7, 0.0, 0.4])
    assert np.all(log["obstacle_position"][k:] == [0.7, 0.0, 0.6])
    assert summary["metrics"]["collision"]["pairs"] > 0
    alive, ports = left_behind(session)
    assert not alive and not ports, (alive, ports)
