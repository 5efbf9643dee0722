"""stack.viz without a browser: the loopback-only server, its clean-up, the offline
HTML (no remote URL, every geometry embedded), the animation frames and real-time playback."""

from __future__ import annotations

import base64
import importlib.metadata
import json
import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import time
import urllib.request
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

import stack
from stack.viz.arm_view import ArmView
from stack.viz.frames import animation_frames
from stack.viz.html_page import OfflineWindow, remote_urls, write_html
from stack.viz.server import _pid_alive, listening_sockets, start_server
from stack.viz.window import close_viewer, connect

FETCH = r'fetch\("data:application/octet-binary;base64,([^"]+)"\)'
REPO = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------- helpers
def wait_until(predicate, timeout: float, period: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()


def listening_ports() -> set[int]:
    return {port for _, port in listening_sockets()}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def html_commands(text: str) -> list[dict]:
    """The meshcat commands embedded in a page written by write_html, decoded."""
    match = re.search(
        r'<script type="application/json" id="meshcat-commands">(.*?)</script>', text, re.S
    )
    assert match, "no embedded command list"
    return [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(match.group(1))]


def ur5():
    dist = importlib.metadata.distribution("example-robot-data")
    urdf = next(f for f in dist.files if str(f).endswith("ur5_robot.urdf"))
    path = Path(dist.locate_file(urdf)).resolve()
    share = next(p for p in path.parents if p.name == "share")
    return stack.load_robot(path, package_dirs=[share])


def placements(robot, q) -> dict[str, np.ndarray]:
    data = robot.model.createData()
    gdata = pin.GeometryData(robot.visual_model)
    pin.forwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
    return {
        g.name: gdata.oMg[i].homogeneous for i, g in enumerate(robot.visual_model.geometryObjects)
    }


def offline_view(robot) -> tuple[ArmView, OfflineWindow]:
    """An ArmView whose scene stays in memory (no server)."""
    import meshcat  # imported by stack.viz already, with its deprecation warning silenced

    window = OfflineWindow()
    return ArmView(robot, meshcat.Visualizer(window=window)), window


@pytest.fixture(scope="module")
def server():
    srv = start_server()
    yield srv
    srv.stop()


# ----------------------------------------------------------------- the package
def test_package_names_are_lazy_and_each_comes_from_its_module():
    code = textwrap.dedent(
        """
        import sys
        import stack.viz as viz
        assert not {"meshcat", "zmq", "umsgpack"} & set(sys.modules), "import stack.viz is heavy"
        for name in viz.__all__:
            obj = getattr(viz, name)
            assert obj is getattr(sys.modules[viz._LAZY[name]], name), name
        print(len(viz.__all__))
        """
    )
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["12"]


# ----------------------------------------------------------------- the server
def test_server_listens_on_loopback_only(server):
    assert server.running
    assert server.web_url == f"http://127.0.0.1:{server.web_port}/static/"
    assert server.zmq_url == f"tcp://127.0.0.1:{server.zmq_port}"
    # every listening socket the child holds, read from /proc/net/tcp{,6} by socket inode
    assert server.listening() == sorted(
        [("127.0.0.1", server.web_port), ("127.0.0.1", server.zmq_port)]
    )
    # no other process or address family listens on those ports for it (no 0.0.0.0, no ::)
    others = [(h, p) for h, p in listening_sockets() if p in (server.web_port, server.zmq_port)]
    assert others == server.listening()
    # reachable on 127.0.0.1 and serves meshcat's page …
    with urllib.request.urlopen(server.web_url, timeout=5) as reply:
        assert reply.status == 200
        assert b"MeshCat" in reply.read()
    # … but not on another loopback address (a wildcard bind would accept this)
    with socket.socket() as s, pytest.raises(ConnectionRefusedError):
        s.settimeout(2)
        s.connect(("127.0.0.2", server.web_port))


def test_busy_port_moves_to_the_next_and_reports_it():
    port, zport = free_port(), free_port()
    with socket.socket() as web_blocker, socket.socket() as zmq_blocker:
        web_blocker.bind(("127.0.0.1", port))
        web_blocker.listen()
        zmq_blocker.bind(("127.0.0.1", zport))
        zmq_blocker.listen()
        with start_server(port=port, zmq_port=zport) as srv:
            assert srv.web_port > port and srv.zmq_port > zport
            assert ("127.0.0.1", srv.web_port) in srv.listening()
            with urllib.request.urlopen(srv.web_url, timeout=5) as reply:
                assert reply.status == 200
        assert not srv.running


def test_stop_leaves_no_process_and_no_port():
    srv = start_server()
    pid, ports = srv.pid, {srv.web_port, srv.zmq_port}
    assert _pid_alive(pid) and ports <= listening_ports()
    srv.stop()
    assert not _pid_alive(pid)
    assert not os.path.exists(f"/proc/{pid}")  # reaped, not a zombie
    assert not ports & listening_ports()
    srv.stop()  # idempotent
    assert not srv.running and srv.listening() == []


def test_context_manager_stops():
    with start_server() as srv:
        pid = srv.pid
        assert _pid_alive(pid)
    assert not _pid_alive(pid)


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killed_parent_leaves_nothing_behind(sig):
    code = textwrap.dedent(
        """
        import time
        from stack.viz.server import start_server
        s = start_server()
        print(s.pid, s.web_port, s.zmq_port, flush=True)
        time.sleep(60)
        """
    )
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env=env)
    pid = None
    try:
        line = child.stdout.readline().decode()
        pid, web_port, zmq_port = (int(x) for x in line.split())
        assert _pid_alive(pid)
        assert {web_port, zmq_port} <= listening_ports()
        child.send_signal(sig)
        child.wait(5)
        assert wait_until(lambda: not _pid_alive(pid), 3.0), "meshcat server outlived its parent"
        assert wait_until(lambda: not {web_port, zmq_port} & listening_ports(), 2.0)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stdout.close()
        if pid is not None and _pid_alive(pid):  # the test failed: clean up by pid
            os.kill(pid, signal.SIGKILL)


def test_invalid_server_arguments():
    with pytest.raises(stack.InvalidArgument, match="IPv4"):
        start_server(host="localhost")
    with pytest.raises(stack.InvalidArgument, match="1..65535"):
        start_server(port=70000)


def test_connect_times_out_instead_of_blocking():
    start = time.monotonic()
    with pytest.raises(stack.ViewerError, match="no answer"):
        connect(f"tcp://127.0.0.1:{free_port()}", timeout=0.3)
    assert time.monotonic() - start < 2.0


def test_get_image_without_a_browser_times_out(server):
    vis = connect(server.zmq_url, timeout=0.5)
    start = time.monotonic()
    with pytest.raises(stack.ViewerError):
        vis.get_image()
    assert time.monotonic() - start < 3.0
    close_viewer(vis)


def test_live_view_reaches_the_server(server, two_link):
    view = ArmView(two_link, server)
    view.display([0.3, -0.5])
    html = view.viewer.static_html()  # meshcat's own snapshot, built by the server
    assert "arm/visuals/link1_0" in json.dumps(
        [umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(FETCH, html)],
        default=str,
    )
    # no browser is connected: waiting for one times out, and the server still answers
    start = time.monotonic()
    assert view.wait_for_browser(timeout=0.3) is False
    assert 0.3 <= time.monotonic() - start < 1.5
    assert view.viewer.window.browsers() == 0
    view.display([0.0, 0.0])
    view.close()


def scene_transforms(viewer) -> dict[str, list]:
    """The server's kept transforms by path, from meshcat's own snapshot."""
    html = viewer.static_html()
    out = {}
    for blob in re.findall(FETCH, html):
        cmd = umsgpack.unpackb(base64.b64decode(blob))
        if cmd.get("type") == "set_transform":
            out[cmd["path"]] = list(cmd["matrix"])
    return out


def test_a_batch_is_sent_once_at_its_end_and_kept_like_single_commands(server):
    """Commands in ``window.batch()`` reach the server only when the block ends, all of them,
    as the same commands sent one by one would (another connection sees the same scene)."""
    import meshcat.geometry as mg

    vis, other = server.visualizer(), server.visualizer()
    T = [np.eye(4) for _ in range(3)]
    for k, M in enumerate(T):
        M[0, 3] = k + 0.5
    with vis.window.batch():
        for k, M in enumerate(T):
            vis[f"batch/n{k}"].set_object(mg.Box([0.1, 0.1, 0.1]))
            vis[f"batch/n{k}"].set_transform(M)
        vis.window.send_control({"type": "set_control", "name": "b", "callback": "() => {}"})
        assert not any("batch" in p for p in scene_transforms(other))  # not sent yet
    kept = scene_transforms(other)
    for k, M in enumerate(T):
        assert np.allclose(np.array(kept[f"/meshcat/batch/n{k}"]).reshape(4, 4).T, M)
    vis.close()
    other.close()


# ----------------------------------------------------------------- animation frames, playback
def test_animation_frames_resample_and_end_on_the_last_sample(two_link):
    t = np.linspace(0.0, 1.0, 11)
    q = np.column_stack([2.0 * t, -t])  # linear in time: interpolation is exact
    times, qs = animation_frames(two_link, t, q, fps=30)
    assert len(times) == 31
    np.testing.assert_allclose(times, np.arange(31) / 30, atol=1e-15)
    np.testing.assert_allclose(qs, np.column_stack([2.0 * times, -times]), atol=1e-12)
    assert np.array_equal(qs[-1], q[-1])
    # a duration that is not a whole number of frames: one more frame, holding q[-1]
    t2 = np.linspace(0.0, 0.51, 52)
    times2, qs2 = animation_frames(two_link, t2, np.column_stack([t2, t2]), fps=10)
    assert len(times2) == 7 and times2[-1] == pytest.approx(0.51)
    assert np.array_equal(qs2[-1], [0.51, 0.51])


def test_play_sleeps_to_the_wall_clock(two_link):
    view, _ = offline_view(two_link)
    t = np.linspace(0.0, 0.6, 61)
    q = np.column_stack([np.sin(t), np.cos(t)])
    wall = view.play(t, q, speed=1.0)
    assert 0.6 <= wall < 0.95
    np.testing.assert_array_equal(view.q, q[-1])
    np.testing.assert_allclose(view._trace_points[-1], two_link.frame_position(q[-1]), atol=1e-12)
    wall2 = view.play(t, q, speed=2.0)
    assert 0.3 <= wall2 < 0.55


def test_play_tells_its_progress_up_to_the_end(two_link):
    view, _ = offline_view(two_link)
    t = np.linspace(0.0, 1.0, 101)
    q = np.column_stack([np.sin(t), np.cos(t)])
    told = []
    view.play(t, q, speed=2.0, progress=lambda shown, total: told.append((shown, total)))
    assert 2 <= len(told) <= 5  # about four times a wall-clock second over 0.5 s, and the end
    assert [total for _, total in told] == [1.0] * len(told)
    shown = [s for s, _ in told]
    assert shown == sorted(shown) and shown[-1] == 1.0


def test_invalid_run_shapes(two_link):
    view, _ = offline_view(two_link)
    with pytest.raises(stack.InvalidArgument, match="shape"):
        view.record_animation(np.arange(3.0), np.zeros((3, 3)))
    with pytest.raises(stack.InvalidArgument, match="non-decreasing"):
        view.play([0.0, 1.0, 0.5], np.zeros((3, 2)))
    with pytest.raises(stack.InvalidArgument, match=r"\(K, 3\)"):
        view.set_desired_path(np.zeros((4, 2)))


def test_hide_and_show_are_scene_properties(two_link):
    view, window = offline_view(two_link)
    view.hide()
    props = [umsgpack.unpackb(p) for p in window.tree["meshcat"]["arm"].properties]
    assert props[-1]["property"] == "visible" and props[-1]["value"] is False
    view.show()
    props = [umsgpack.unpackb(p) for p in window.tree["meshcat"]["arm"].properties]
    assert props[-1]["value"] is True


# ----------------------------------------------------------------- the HTML file
def test_html_is_offline_and_holds_the_two_link_geometry(two_link, tmp_path):
    t = np.linspace(0.0, 1.0, 101)
    q = np.column_stack([0.3 + t, -0.8 * t])
    x_ref = np.column_stack([0.5 + 0.1 * np.cos(t), np.zeros_like(t), 0.4 + 0.1 * np.sin(t)])
    path = write_html(two_link, t, q, tmp_path / "run.html", x_ref_world=x_ref)
    text = path.read_text(encoding="utf-8")

    # nothing remote: no URL but main.min.js's two XML namespace names, no external script,
    # stylesheet or frame, and a CSP that forbids every fetch
    assert remote_urls(text) == []
    assert set(re.findall(r"https?://[^\s\"'<>)]*", text)) <= {"http://www.w3.org/1999/xhtml"}
    assert not re.search(r"<(script|img|iframe|link)[^>]*\b(src|href)\s*=", text, re.I)
    assert "default-src 'none'" in text
    assert "MeshCat.Viewer" in text and len(text) > 800_000  # main.min.js is inlined

    cmds = html_commands(text)
    objects = {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}
    geoms = {}
    for path_, obj in objects.items():
        for g in obj.get("geometries", []):
            geoms[path_] = g
    base = geoms["/meshcat/arm/visuals/base_0"]
    assert base["type"] == "BoxGeometry"
    assert (base["width"], base["height"], base["depth"]) == pytest.approx((0.15, 0.15, 0.05))
    link1 = geoms["/meshcat/arm/visuals/link1_0"]
    assert link1["type"] == "CylinderGeometry"
    assert (link1["radiusTop"], link1["height"]) == pytest.approx((0.02, 0.5))
    assert geoms["/meshcat/arm/visuals/link2_0"]["height"] == pytest.approx(0.4)
    assert geoms["/meshcat/arm/visuals/tip_0"]["type"] == "SphereGeometry"
    # the desired path: a line through the given points (float32)
    line = geoms["/meshcat/arm_desired_path"]["data"]["attributes"]["position"]
    pts = np.frombuffer(line["array"].data, dtype=np.float32).reshape(-1, 3)
    np.testing.assert_allclose(pts, x_ref, atol=1e-6)
    trace = geoms["/meshcat/arm_ee_trace"]["data"]["attributes"]["position"]
    tr = np.frombuffer(trace["array"].data, dtype=np.float32).reshape(-1, 3)
    np.testing.assert_allclose(tr[-1], two_link.frame_position(q[-1]), atol=1e-6)

    # the animation: one clip per geometry, 31 frames at 30 fps, ending on q[-1]
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    assert anim["options"]["loopMode"] == 2200 and anim["options"]["clampWhenFinished"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert set(clips) == {
        f"/meshcat/arm/visuals/{g.name}" for g in two_link.visual_model.geometryObjects
    }
    final = placements(two_link, q[-1])
    for name, T in final.items():
        clip = clips[f"/meshcat/arm/visuals/{name}"]
        assert clip["fps"] == 30
        tracks = {tr["name"]: tr["keys"] for tr in clip["tracks"]}
        assert len(tracks[".position"]) == 31 and tracks[".position"][-1]["time"] == 30
        np.testing.assert_allclose(tracks[".position"][-1]["value"], T[:3, 3], atol=1e-12)
        x, y, z, w = tracks[".quaternion"][-1]["value"]
        R = pin.Quaternion(w, x, y, z).toRotationMatrix()
        np.testing.assert_allclose(R, T[:3, :3], atol=1e-12)


def test_path_dots_carry_the_paths_colour(two_link):
    """meshcat's PointsMaterial reads its colours from the vertices (vertexColors is always
    on): each dot of the trace and the desired path gets the line's colour, not black."""
    view, window = offline_view(two_link)
    points = np.array([[0.5, 0.0, 0.4], [0.6, 0.0, 0.45], [0.7, 0.0, 0.5]])
    view.set_desired_path(points)
    view.set_trace(points, color=0x123456)
    for name, color in (("arm_desired_path_dots", 0x2CA02C), ("arm_ee_trace_dots", 0x123456)):
        obj = umsgpack.unpackb(window.tree["meshcat"][name].object)["object"]
        (geometry,) = obj["geometries"]
        rgb = np.frombuffer(geometry["data"]["attributes"]["color"]["array"].data, np.float32)
        expected = [(color >> 16 & 255) / 255, (color >> 8 & 255) / 255, (color & 255) / 255]
        np.testing.assert_allclose(rgb.reshape(-1, 3), np.tile(expected, (3, 1)), atol=1e-7)


def test_html_embeds_the_ur5_meshes(tmp_path):
    robot = ur5()
    t = np.linspace(0.0, 0.5, 6)
    q = np.outer(t, np.linspace(0.2, 1.2, robot.nq))
    text = write_html(robot, t, q, tmp_path / "ur5.html").read_text(encoding="utf-8")
    assert remote_urls(text) == []
    objects = {
        c["path"]: c["object"]["object"] for c in html_commands(text) if c["type"] == "set_object"
    }
    assert len(robot.visual_model.geometryObjects) == 7
    for g in robot.visual_model.geometryObjects:
        obj = objects[f"/meshcat/arm/visuals/{g.name}"]
        assert obj["type"] == "_meshfile_object" and obj["format"] == "dae"
        assert obj["data"] == Path(g.meshPath).read_text()  # the whole mesh file, inline
    assert len(text) > 6_000_000
