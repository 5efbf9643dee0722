"""The Meshcat views in a real browser: Debian's Chromium, headless, driven by Playwright.

Checks, for the live page served by start_server and for the offline HTML of write_html: the
arm's geometry is in the three.js scene; every geometry node's ``matrixWorld`` equals
Pinocchio's placement to 1e-6 (meshcat's scene root is rotated by Rx(-90°) into three.js's
y-up world, so the expected matrix is ``Rx(-pi/2) @ oMg @ diag(meshScale, 1)``); hiding the arm
changes the canvas; the replay ends on the run's last configuration; the server listens on
loopback only and leaves no process or port behind.

Needs ``/usr/bin/chromium`` and the ``playwright`` Python package (``.ci/install-browser``
installs both; Playwright's own browser download is never used). Without them these tests fail.
"""

from __future__ import annotations

import importlib.metadata
import io
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import stack
from stack.viz.arm_view import ArmView
from stack.viz.frames import animation_frames
from stack.viz.html_page import write_html
from stack.viz.server import _pid_alive, listening_sockets, start_server

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
INSTALL_HINT = "run `bash .ci/install-browser` (Debian's chromium and the playwright package)"
TOL = 1e-6  # matrix entries [m or 1]

# walks meshcat's scene tree without creating nodes (scene_tree.find would create them)
JS_NODES = """(paths) => {
  viewer.scene.updateMatrixWorld(true);
  const out = {};
  for (const p of paths) {
    let node = viewer.scene_tree;
    for (const part of p.split('/').filter(x => x.length > 0)) {
      node = node && node.children[part];
    }
    if (!node) { out[p] = null; continue; }
    const child = node.children['<object>'];
    const obj = child ? child.object : null;
    let vertices = 0;
    if (obj) obj.traverse(o => {
      if (o.geometry && o.geometry.attributes && o.geometry.attributes.position)
        vertices += o.geometry.attributes.position.count;
    });
    out[p] = {
      matrix: Array.from(node.object.matrixWorld.elements),
      vertices: vertices,
      type: obj && obj.geometry ? obj.geometry.type : null,
      visible: node.object.visible,
    };
  }
  return out;
}"""
JS_TWO_FRAMES = "() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))"


# ----------------------------------------------------------------- helpers
def ur5():
    dist = importlib.metadata.distribution("example-robot-data")
    urdf = next(f for f in dist.files if str(f).endswith("ur5_robot.urdf"))
    path = Path(dist.locate_file(urdf)).resolve()
    share = next(p for p in path.parents if p.name == "share")
    return stack.load_robot(path, package_dirs=[share])


def node_paths(robot) -> dict[str, str]:
    return {g.name: f"/meshcat/arm/visuals/{g.name}" for g in robot.visual_model.geometryObjects}


def expected_world(robot, q) -> dict[str, np.ndarray]:
    """Pinocchio's geometry placements at ``q`` as three.js world matrices."""
    data = robot.model.createData()
    gdata = pin.GeometryData(robot.visual_model)
    pin.forwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
    Rx = pin.SE3(pin.rpy.rpyToMatrix(-np.pi / 2, 0.0, 0.0), np.zeros(3)).homogeneous
    return {
        g.name: Rx @ gdata.oMg[i].homogeneous @ np.diag(np.append(g.meshScale, 1.0))
        for i, g in enumerate(robot.visual_model.geometryObjects)
    }


def page_nodes(page, robot) -> dict[str, dict | None]:
    paths = node_paths(robot)
    raw = page.evaluate(JS_NODES, list(paths.values()))
    return {name: raw[p] for name, p in paths.items()}


def matrix_errors(page, robot, q) -> dict[str, float]:
    """max |page matrixWorld − expected| per geometry (three.js stores column-major)."""
    nodes = page_nodes(page, robot)
    errs = {}
    for name, T in expected_world(robot, q).items():
        node = nodes[name]
        if node is None:
            errs[name] = np.inf
            continue
        M = np.array(node["matrix"]).reshape(4, 4).T
        errs[name] = float(np.max(np.abs(M - T)))
    return errs


def wait_for_pose(page, robot, q, timeout: float = 10.0) -> dict[str, float]:
    deadline = time.monotonic() + timeout
    while True:
        errs = matrix_errors(page, robot, q)
        if max(errs.values()) < TOL or time.monotonic() > deadline:
            return errs
        time.sleep(0.05)


def wait_for_geometry(page, robot, min_vertices: int = 1, timeout: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        nodes = page_nodes(page, robot)
        if all(n and n["vertices"] >= min_vertices for n in nodes.values()):
            return nodes
        if time.monotonic() > deadline:
            return nodes
        time.sleep(0.1)


def canvas_pixels(page) -> np.ndarray:
    from PIL import Image

    page.evaluate(JS_TWO_FRAMES)
    png = page.locator("canvas").first.screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def changed_pixels(a: np.ndarray, b: np.ndarray) -> int:
    return int(np.count_nonzero(np.abs(a - b).max(axis=2) > 16))


def processes_mentioning(text: str) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        if text.encode() in cmdline and _pid_alive(int(entry)):
            found.append(int(entry))
    return found


# ----------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def browser():
    """A persistent headless Chromium context with a fresh profile; fails without Chromium."""
    if not os.access(CHROMIUM, os.X_OK):
        pytest.fail(f"Chromium is not installed at {CHROMIUM}: {INSTALL_HINT}", pytrace=False)
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail(f"the playwright Python package is missing: {INSTALL_HINT}", pytrace=False)
    profile = tempfile.mkdtemp(prefix="stack-chromium-")
    pw = sync_playwright().start()
    try:
        context = pw.chromium.launch_persistent_context(
            profile,
            executable_path=CHROMIUM,
            headless=True,
            args=CHROMIUM_ARGS,
            viewport={"width": 800, "height": 600},
        )
    except Exception:
        pw.stop()
        raise
    yield context
    context.close()
    pw.stop()
    # the browser is gone: no process still runs with this profile
    deadline = time.monotonic() + 5.0
    while processes_mentioning(profile) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = processes_mentioning(profile)
    shutil.rmtree(profile, ignore_errors=True)
    assert not left, f"Chromium processes left behind: {left}"


@pytest.fixture(scope="module")
def live(browser, two_link):
    """The two_link arm on a live server, with a page connected to it."""
    server = start_server()
    try:
        view = ArmView(two_link, server)
        page = browser.new_page()
        page.goto(server.web_url)
        page.wait_for_function(
            "() => window.viewer && viewer.connection && viewer.connection.readyState === 1",
            timeout=15_000,
        )
        yield server, view, page
        page.close()
        view.close()
    finally:
        server.stop()


# ----------------------------------------------------------------- the browser itself
def test_chromium_and_playwright_are_installed():
    assert os.access(CHROMIUM, os.X_OK), f"Chromium is not installed at {CHROMIUM}: {INSTALL_HINT}"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.fail(f"the playwright Python package is missing: {INSTALL_HINT}")


# ----------------------------------------------------------------- the live page
def test_live_page_has_the_arm_geometry(live, two_link):
    _, view, page = live
    assert view.wait_for_browser(timeout=5.0)
    assert view.viewer.window.browsers() == 1
    nodes = wait_for_geometry(page, two_link)
    assert len(nodes) == 6
    types = {name: n["type"] if n else None for name, n in nodes.items()}
    assert types == {
        "base_0": "BoxGeometry",
        "link1_0": "CylinderGeometry",
        "link1_1": "CylinderGeometry",
        "link2_0": "CylinderGeometry",
        "link2_1": "CylinderGeometry",
        "tip_0": "SphereGeometry",
    }
    assert all(n["vertices"] > 0 for n in nodes.values())


@pytest.mark.parametrize("q", [[0.7, -1.2], [-2.0, 2.5]])
def test_live_matrices_match_pinocchio(live, two_link, q):
    _, view, page = live
    view.display(q)
    errs = wait_for_pose(page, two_link, q)
    assert max(errs.values()) < TOL, errs
    # meshcat's scene root: Rx(-pi/2), three.js is y-up
    root = np.array(page.evaluate("() => Array.from(viewer.scene.matrixWorld.elements)"))
    Rx = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=float)
    np.testing.assert_allclose(root.reshape(4, 4).T, Rx, atol=1e-12)


def test_live_hiding_the_arm_changes_the_canvas(live, two_link):
    _, view, page = live
    view.show()
    view.display([0.9, -0.6])
    assert max(wait_for_pose(page, two_link, [0.9, -0.6]).values()) < TOL
    shown = canvas_pixels(page)
    view.hide()
    page.wait_for_function(
        "() => !viewer.scene_tree.children['meshcat'].children['arm'].object.visible"
    )
    hidden = canvas_pixels(page)
    view.show()
    page.wait_for_function(
        "() => viewer.scene_tree.children['meshcat'].children['arm'].object.visible"
    )
    again = canvas_pixels(page)
    n_hidden, n_again = changed_pixels(shown, hidden), changed_pixels(shown, again)
    assert n_hidden > 500, f"only {n_hidden} pixels changed when the arm was hidden"
    assert n_again < 50, f"{n_again} pixels differ after showing the arm again"


def test_live_animation_replays_to_the_last_configuration(live, two_link):
    _, view, page = live
    t = np.linspace(0.0, 1.0, 201)
    q = np.column_stack([0.2 + 1.5 * t, -0.4 - np.sin(2.0 * t)])
    fps = 30
    view.record_animation(t, q, fps=fps)
    page.wait_for_function("() => viewer.animator.duration > 0 && viewer.animator.playing")
    assert page.evaluate("() => viewer.animator.duration") == pytest.approx(1.0, abs=1e-6)
    page.evaluate(
        "() => { viewer.animator.pause(); viewer.animator.seek(viewer.animator.duration); }"
    )
    errs = matrix_errors(page, two_link, q[-1])
    assert max(errs.values()) < TOL, errs
    times, qs = animation_frames(two_link, t, q, fps)
    k = 13
    page.evaluate(f"() => viewer.animator.seek({k / fps!r})")
    errs = matrix_errors(page, two_link, qs[k])
    assert max(errs.values()) < TOL, errs


def test_live_server_listens_on_loopback_only(live):
    server, _, page = live
    assert page.url.startswith("http://127.0.0.1:")
    sockets = server.listening()
    assert sockets == sorted([("127.0.0.1", server.web_port), ("127.0.0.1", server.zmq_port)])
    with socket.socket() as s, pytest.raises(ConnectionRefusedError):
        s.settimeout(2)
        s.connect(("127.0.0.2", server.web_port))


# ----------------------------------------------------------------- the HTML file
def open_html(browser, path: Path):
    page = browser.new_page()
    requests, console = [], []
    page.on("request", lambda r: requests.append(r.url))
    page.on("console", lambda m: console.append(m.text))
    page.goto(path.as_uri())
    page.wait_for_function("() => window.meshcat_commands_loaded > 0", timeout=30_000)
    return page, requests, console


def test_html_replays_offline_and_ends_on_the_last_configuration(browser, two_link, tmp_path):
    t = np.linspace(0.0, 0.8, 161)
    q = np.column_stack([0.1 + 2.0 * t, 0.3 - 1.5 * t**2])
    path = write_html(two_link, t, q, tmp_path / "run.html", fps=30)
    page, requests, console = open_html(browser, path)
    try:
        nodes = wait_for_geometry(page, two_link)
        assert all(n and n["vertices"] > 0 for n in nodes.values()), nodes
        # it plays by itself once and stops on the last frame
        page.wait_for_function(
            "() => viewer.animator.duration > 0 && !viewer.animator.playing", timeout=15_000
        )
        assert page.evaluate("() => viewer.animator.duration") == pytest.approx(24 / 30, abs=1e-6)
        errs = matrix_errors(page, two_link, q[-1])
        assert max(errs.values()) < TOL, errs
        # seeking (the page's time scrubber) shows the recorded frames
        times, qs = animation_frames(two_link, t, q, 30)
        page.evaluate("() => viewer.animator.seek(10 / 30)")
        errs = matrix_errors(page, two_link, qs[10])
        assert max(errs.values()) < TOL, errs
        page.evaluate("() => viewer.animator.seek(viewer.animator.duration)")
        errs = matrix_errors(page, two_link, q[-1])
        assert max(errs.values()) < TOL, errs
        # nothing but the file itself was requested, and the CSP blocked nothing
        assert [u for u in requests if not u.startswith("data:")] == [path.as_uri()]
        assert not [m for m in console if "Content Security Policy" in m], console
    finally:
        page.close()


def test_html_of_a_meshed_arm_shows_its_meshes(browser, tmp_path):
    robot = ur5()
    t = np.linspace(0.0, 0.5, 51)
    q = np.outer(t, np.array([1.0, -1.5, 2.0, -1.0, 1.2, 0.8]))
    path = write_html(robot, t, q, tmp_path / "ur5.html", fps=20)
    page, requests, _ = open_html(browser, path)
    try:
        nodes = wait_for_geometry(page, robot, min_vertices=100)
        assert len(nodes) == 7
        assert all(n and n["vertices"] >= 100 for n in nodes.values()), {
            k: n and n["vertices"] for k, n in nodes.items()
        }
        page.evaluate(
            "() => { viewer.animator.pause(); viewer.animator.seek(viewer.animator.duration); }"
        )
        errs = matrix_errors(page, robot, q[-1])
        assert max(errs.values()) < TOL, errs
        assert [u for u in requests if not u.startswith("data:")] == [path.as_uri()]
    finally:
        page.close()


def test_html_obstacles_and_segment_sit_where_pinocchio_puts_them(browser, two_link, tmp_path):
    """Each obstacle node's matrixWorld is Rx(-pi/2) @ its placement (three.js's y-up root);
    seeking frame k puts the shown segment's axis ends on Collision's witness points."""
    from stack.collision.distance import Collision
    from stack.collision.obstacles import parse_obstacle
    from stack.viz.obstacle_view import segment_matrix

    obstacles = [parse_obstacle("sphere:0.7,0,0.4,0.05", 1),
                 parse_obstacle("box:0.2,0.15,0.7,0.1,0.05,0.2,0.3,-0.2,0.5", 2),
                 parse_obstacle("capsule:-0.3,-0.1,0.5,0.04,0.2,1.0,0.4,-0.7", 3)]
    collision = Collision(two_link, obstacles)
    t = np.linspace(0.0, 1.0, 101)
    q = np.column_stack([0.2 + 0.8 * t, -0.4 - 0.6 * t])
    path = write_html(two_link, t, q, tmp_path / "run.html", fps=30, collision=collision)
    page, _, _ = open_html(browser, path)
    Rx = pin.SE3(pin.rpy.rpyToMatrix(-np.pi / 2, 0.0, 0.0), np.zeros(3)).homogeneous
    try:
        paths = [f"/meshcat/obstacles/{o.name}" for o in obstacles]
        nodes = page.evaluate(JS_NODES, paths)
        for ob, p in zip(obstacles, paths):
            assert nodes[p]["vertices"] > 0, p
            M = np.array(nodes[p]["matrix"]).reshape(4, 4).T
            np.testing.assert_allclose(M, Rx @ ob.placement.homogeneous, atol=TOL)
        times, qs = animation_frames(two_link, t, q, 30)
        for k in (0, 12, 30):
            page.evaluate(f"() => {{ viewer.animator.pause(); viewer.animator.seek({k / 30!r}); }}")
            d, _, pa, pb = collision.closest(qs[k])
            kind = "below" if d < collision.margin else "clear"
            p = f"/meshcat/arm_closest/{kind}"
            M = np.array(page.evaluate(JS_NODES, [p])[p]["matrix"]).reshape(4, 4).T
            np.testing.assert_allclose(M, Rx @ segment_matrix(pa, pb), atol=TOL)
    finally:
        page.close()


# ----------------------------------------------------------------- clean-up
def test_stopping_the_live_server_leaves_nothing(live):
    server, _, _ = live
    pid, ports = server.pid, {server.web_port, server.zmq_port}
    assert _pid_alive(pid)
    server.stop()
    assert not _pid_alive(pid)
    assert not ports & {port for _, port in listening_sockets()}


# ----------------------------------------------------------------- the view's framing
# every vertex of the arm projected by the page's camera (normalised device coordinates,
# −1..1 across the canvas), and the desired path's dots' size on the canvas [px]
JS_FRAMING = """() => {
  viewer.controls.update();
  viewer.camera.updateMatrixWorld(true);
  viewer.scene.updateMatrixWorld(true);
  const V = viewer.camera.position.constructor, out = [];
  const meshcat = viewer.scene_tree.children['meshcat'];
  meshcat.children['arm'].object.traverse(o => {
    const pos = o.geometry && o.geometry.attributes && o.geometry.attributes.position;
    if (!pos) return;
    const step = Math.max(1, Math.floor(pos.count / 200));
    for (let i = 0; i < pos.count; i += step) {
      const p = new V(pos.getX(i), pos.getY(i), pos.getZ(i)).applyMatrix4(o.matrixWorld)
        .project(viewer.camera);
      out.push([p.x, p.y]);
    }
  });
  let dot_px = null;
  const dots = meshcat.children['arm_desired_path_dots'];
  if (dots) {
    const obj = dots.children['<object>'].object;
    obj.geometry.computeBoundingSphere();
    const centre = obj.geometry.boundingSphere.center.clone().applyMatrix4(obj.matrixWorld);
    const distance = viewer.camera.position.distanceTo(centre);
    const h = viewer.renderer.domElement.height;
    dot_px = obj.material.size * (h / 2) / (distance * Math.tan(viewer.camera.fov * Math.PI / 360));
  }
  return {ndc: out, dot_px: dot_px};
}"""


def framing_in(page) -> tuple[np.ndarray, float | None]:
    out = page.evaluate(JS_FRAMING)
    return np.array(out["ndc"]), out["dot_px"]


@pytest.mark.parametrize("name", ["two_link", "panda"])
def test_the_view_frames_the_arm_and_its_path_at_a_visible_size(browser, name, tmp_path):
    """The camera looks at the arm from a distance for its size: all of it on the canvas and
    at least 40 % of the canvas's half-width or half-height from its centre; the path's dots
    at least 3 px across, on the 2-link arm and the 7-DOF Panda alike."""
    robot = stack.load_robot(name)
    from stack.task_space import TaskSpace

    task = TaskSpace(robot)
    angle = np.linspace(0.0, 2.0 * np.pi, 60)
    path = task.world_points(np.tile(task.x(robot.home), (60, 1)))
    path[:, 0] += 0.1 * np.cos(angle)
    path[:, 2] += 0.1 * np.sin(angle)
    t = np.linspace(0.0, 1.0, 11)
    html = write_html(robot, t, np.tile(robot.home, (11, 1)), tmp_path / "run.html",
                      x_ref_world=path)
    page, _, _ = open_html(browser, html)
    try:
        page.evaluate(JS_TWO_FRAMES)
        ndc, dot_px = framing_in(page)
    finally:
        page.close()
    assert len(ndc) > 50
    assert np.all(np.abs(ndc) <= 1.0), "part of the arm is off the canvas"
    span = (ndc.max(axis=0) - ndc.min(axis=0)) / 2.0  # fraction of the canvas's width, height
    assert span.max() >= 0.4, f"the arm fills only {span} of the canvas"
    assert dot_px >= 3.0
