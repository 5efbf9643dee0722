"""Obstacles and the closest pair in the browser, without a browser: the obstacle nodes at their
poses, the witness segment on Collision's witness points at every frame (live and animated),
the interactive sliders moving the obstacle in the collision model (checked by coal alone), and
the session's distance record."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from stack.collision.distance import Collision
from stack.collision.obstacles import Obstacle, parse_obstacle
from stack.live.driver import _Obstacles
from stack.live.obstacles import TRAVEL, arm_size
from stack.live.page import Panel
from stack.live.session import LiveSession
from stack.presets import preset
from stack.scenario import build
from stack.viz.arm_view import SCENE_ROOT_ROTATION, ArmView
from stack.viz.frames import animation_frames
from stack.viz.html_page import OfflineWindow, write_html
from stack.viz.obstacle_view import HIDDEN_SCALE, ObstacleView
from tests.test_collision import _coal_min_distances

TOL = 1e-9  # [m]
# beside the 2-link arm's circle (world x–z plane): a sphere, a turned box, a turned capsule
OBSTACLES = [parse_obstacle("sphere:0.7,0,0.4,0.05", 1),
             parse_obstacle("box:0.2,0.15,0.7,0.1,0.05,0.2,0.3,-0.2,0.5", 2),
             parse_obstacle("capsule:-0.3,-0.1,0.5,0.04,0.2,1.0,0.4,-0.7", 3)]


def offline(robot):
    import meshcat  # imported by stack.viz already, with its deprecation warning silenced

    window = OfflineWindow()
    return ArmView(robot, meshcat.Visualizer(window=window)), window


def node(window, path: str):
    n = window.tree
    for part in path.strip("/").split("/"):
        n = n[part]
    return n


def transform(window, path: str) -> np.ndarray:
    """The node's last set_transform, 4×4 (meshcat sends it column-major)."""
    return np.array(umsgpack.unpackb(node(window, path).transform)["matrix"]).reshape(4, 4).T


def segment_ends(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the unit cylinder's axis ends (0, ∓½, 0) go under T [m]."""
    return (T @ [0, -0.5, 0, 1])[:3], (T @ [0, 0.5, 0, 1])[:3]


@pytest.fixture(scope="module")
def two_link_collision(two_link):
    return Collision(two_link, OBSTACLES)


def test_each_obstacle_node_is_its_pose_and_shape(two_link, two_link_collision):
    view, window = offline(two_link)
    ObstacleView(view.viewer, OBSTACLES, 0.01, view.scale)
    for ob in OBSTACLES:
        path = f"/meshcat/obstacles/{ob.name}"
        T = transform(window, path)
        expected = pin.SE3(pin.rpy.rpyToMatrix(*ob.rpy), np.array(ob.position)).homogeneous
        np.testing.assert_allclose(T, expected, atol=1e-15)
        # in three.js's y-up world (meshcat's root turned by Rx(−90°)): (x, y, z) → (x, z, −y)
        world = SCENE_ROOT_ROTATION @ T
        np.testing.assert_allclose(world[:3, 3], [ob.position[0], ob.position[2],
                                                  -ob.position[1]], atol=1e-15)
        obj = umsgpack.unpackb(node(window, path).object)["object"]
        (geometry,) = obj["geometries"]
        assert obj["materials"][0]["transparent"] and obj["materials"][0]["opacity"] < 1
        if ob.shape == "sphere":
            assert geometry["type"] == "SphereGeometry" and geometry["radius"] == 0.05
        elif ob.shape == "box":
            assert geometry["type"] == "BoxGeometry"
            assert (geometry["width"], geometry["height"], geometry["depth"]) == (0.1, 0.05, 0.2)
        else:  # a capsule mesh along its own z: every vertex R from the axis segment
            attrs = geometry["data"]["attributes"]
            v = np.frombuffer(attrs["position"]["array"].data, np.float32).reshape(-1, 3)
            n = np.frombuffer(attrs["normal"]["array"].data, np.float32).reshape(-1, 3)
            radius, length = ob.size
            axis = np.zeros_like(v)
            axis[:, 2] = np.clip(v[:, 2], -length / 2, length / 2)
            np.testing.assert_allclose(np.linalg.norm(v - axis, axis=1), radius, atol=1e-6)
            assert v[:, 2].max() == pytest.approx(length / 2 + radius, abs=1e-6)
            np.testing.assert_allclose(n * radius, v - axis, atol=1e-6)  # outward normals


@pytest.mark.parametrize("q", [[0.3, -0.8], [0.0, 0.5], [1.2, -1.9], [-0.4, 2.0]])
def test_the_segment_joins_collisions_witness_points(two_link, two_link_collision, q):
    view, window = offline(two_link)
    shown = ObstacleView(view.viewer, OBSTACLES, two_link_collision.margin, view.scale)
    d, _, pa, pb = two_link_collision.closest(np.array(q))
    shown.show_closest(pa, pb, d)
    kind, other = ("below", "clear") if d < two_link_collision.margin else ("clear", "below")
    ends = segment_ends(transform(window, f"/meshcat/arm_closest/{kind}"))
    np.testing.assert_allclose(ends[0], pa, atol=TOL)
    np.testing.assert_allclose(ends[1], pb, atol=TOL)
    assert np.linalg.norm(ends[1] - ends[0]) == pytest.approx(abs(d), abs=TOL)
    hidden = transform(window, f"/meshcat/arm_closest/{other}")
    assert np.allclose(np.diag(hidden)[:3], HIDDEN_SCALE)


def html_animation(text: str) -> dict:
    match = re.search(r'id="meshcat-commands">(.*?)</script>', text, re.S)
    commands = [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(match.group(1))]
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    return {a["path"]: {tr["name"]: [k["value"] for k in tr["keys"]] for tr in a["clip"]["tracks"]}
            for a in anim["animations"]}


def keyed_ends(clip: dict, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x, y, z, w = clip[".quaternion"][k]
    R = pin.Quaternion(w, x, y, z).toRotationMatrix()
    T = np.eye(4)
    T[:3, :3] = R @ np.diag(clip[".scale"][k])
    T[:3, 3] = clip[".position"][k]
    return (*segment_ends(T), np.array(clip[".scale"][k]))


def test_the_html_animation_keys_the_segment_at_every_frame(two_link, tmp_path):
    collision = Collision(two_link, OBSTACLES[:1])
    t = np.linspace(0.0, 1.0, 101)
    q = np.column_stack([0.2 + 0.8 * t, -0.4 - 0.6 * t])
    text = write_html(two_link, t, q, tmp_path / "run.html", collision=collision).read_text()
    clips = html_animation(text)
    times, qs = animation_frames(two_link, t, q, 30)
    clear, below = clips["/meshcat/arm_closest/clear"], clips["/meshcat/arm_closest/below"]
    assert len(clear[".position"]) == len(qs) == 31
    kinds = set()
    for k, qk in enumerate(qs):
        d, _, pa, pb = collision.closest(qk)
        kind = "below" if d < collision.margin else "clear"
        kinds.add(kind)
        pa_k, pb_k, scale = keyed_ends(below if kind == "below" else clear, k)
        np.testing.assert_allclose(pa_k, pa, atol=TOL)
        np.testing.assert_allclose(pb_k, pb, atol=TOL)
        _, _, hidden = keyed_ends(clear if kind == "below" else below, k)
        assert np.allclose(hidden, HIDDEN_SCALE)
    assert kinds == {"clear", "below"}  # this run passes within the margin and out again
    assert "/meshcat/obstacles/sphere_1" not in clips  # it does not move


def test_logged_obstacle_positions_are_keyed_and_used_for_the_segment(two_link, tmp_path):
    collision = Collision(two_link, OBSTACLES[:1])
    t = np.linspace(0.0, 1.0, 11)
    q = np.tile([0.3, -0.8], (11, 1))
    positions = np.tile(OBSTACLES[0].position, (11, 1))
    positions[5:, 2] = 0.3  # moved down 0.1 m at t = 0.5 s
    text = write_html(two_link, t, q, tmp_path / "run.html", collision=collision,
                      obstacle_positions=positions, fps=10).read_text()
    clips = html_animation(text)
    keyed = np.array(clips["/meshcat/obstacles/sphere_1"][".position"])
    np.testing.assert_allclose(keyed, positions, atol=1e-15)
    moved = Collision(two_link, [Obstacle("sphere", (0.05,), (0.7, 0.0, 0.3), name="sphere_1")])
    clip = clips["/meshcat/arm_closest/clear"]
    for k, c in ((0, collision), (7, moved)):
        _, _, pa, pb = c.closest(q[k])
        pa_k, pb_k, _ = keyed_ends(clip, k)
        np.testing.assert_allclose(pa_k, pa, atol=TOL)
        np.testing.assert_allclose(pb_k, pb, atol=TOL)
    assert collision.obstacle_positions()[0, 2] == 0.4  # the run's model is left as it was


# ----------------------------------------------------------------- interactive
class FakeWindow:
    """The live window's panel side: the controls sent, and page messages to hand out."""

    def __init__(self):
        self.sent, self.queue = [], []

    def send_control(self, command):
        self.sent.append(command)

    def events(self):
        out, self.queue = self.queue, []
        return out


@pytest.fixture
def panda_session():
    return LiveSession(build(preset("obstacle-panda-circle").replace(
        controller="qp-inverse-dynamics", duration=2.0)))


def test_a_slider_moves_the_obstacle_for_the_plant_and_the_law(panda_session):
    s = panda_session
    window = FakeWindow()
    panel = Panel(s, window)
    panel.build()
    sliders = {c["name"]: c for c in window.sent if "min" in c}
    z = sliders["sphere_1 z [m]"]
    assert z["value"] == 0.367
    travel = TRAVEL * arm_size(s.robot)
    assert (z["min"], z["max"]) == pytest.approx((0.367 - travel, 0.367 + travel))
    s.advance_to(0.5)
    window.queue = [{"name": "sphere_1 x [m]", "value": 0.33, "received": 1.0},
                    {"name": "sphere_1 z [m]", "value": 0.44, "received": 1.0}]
    events = [e for e, _ in panel.poll()]
    assert events[-1].kind == "obstacle" and events[-1].accepted
    assert events[-1].value == [0.33, 0.1, 0.44]
    law = s.controller.avoidance.collision  # the QP law's own copy of the pairs
    for c in (s.plant.collision, law):
        np.testing.assert_array_equal(c.obstacle_positions(), [[0.33, 0.1, 0.44]])
    # the distances both use now are coal's, recomputed alone with the sphere moved
    settings = s.setup.settings["collision"]
    moved = [dict(settings["obstacles"][0], position=[0.33, 0.1, 0.44])]
    names = settings["pair_names"]
    expected = _coal_min_distances(s.robot, [s.q], moved, names)[0]
    assert s.plant.collision.closest(s.q)[0] == pytest.approx(expected, abs=TOL)
    assert law.closest(s.q)[0] == pytest.approx(expected, abs=TOL)
    s.advance_to(1.0)
    log = s.log({})
    after = log.t >= 0.5 - 1e-9
    where = log.extra["obstacle_position"]
    assert np.all(where[after] == [0.33, 0.1, 0.44]) and np.all(where[~after] == [0.3069, 0.1,
                                                                                   0.367])
    # the session's d_min: coal's at each logged q, the sphere where the log says it was
    start = [settings["obstacles"][0]]
    for rows, obstacles in ((~after, start), (after, moved)):
        d = _coal_min_distances(s.robot, log.q[rows][::10], obstacles, names)
        np.testing.assert_allclose(log.extra["d_min"][rows][::10], d, atol=TOL)
    assert log.collision["pairs"] == len(names)
    assert log.collision["d_min"]["distance"] == pytest.approx(log.extra["d_min"].min())


def test_a_move_onto_the_base_is_refused_and_reset_puts_it_back(panda_session):
    s = panda_session
    window = FakeWindow()
    panel = Panel(s, window)
    panel.build()
    event = s.set_obstacle(0, [0.0, 0.0, 0.05])
    assert not event.accepted and "overlaps the arm's base" in event.note
    np.testing.assert_array_equal(s.obstacles.positions, [[0.3069, 0.1, 0.367]])
    window.queue = [{"name": "sphere_1 y [m]", "value": "far"}]
    (event, _), = panel.poll()
    assert not event.accepted and event.note == "a slider takes a number"
    assert s.set_obstacle(0, [0.4, 0.2, 0.5]).accepted
    s.reset()
    np.testing.assert_array_equal(s.obstacles.positions, [[0.3069, 0.1, 0.367]])
    np.testing.assert_array_equal(s.controller.avoidance.collision.obstacle_positions(),
                                  [[0.3069, 0.1, 0.367]])


def test_the_live_view_follows_the_move_and_draws_the_segment(panda_session):
    s = panda_session
    view, window = offline(s.robot)
    scene = _Obstacles(view, s.obstacles)
    s.advance_to(0.3)
    assert s.set_obstacle(0, [0.32, 0.12, 0.40]).accepted
    scene.show(s.q)
    T = transform(window, "/meshcat/obstacles/sphere_1")
    np.testing.assert_array_equal(T[:3, 3], [0.32, 0.12, 0.40])
    d, _, pa, pb = s.plant.collision.closest(s.q)
    kind = "below" if d < s.plant.collision.margin else "clear"
    ends = segment_ends(transform(window, f"/meshcat/arm_closest/{kind}"))
    np.testing.assert_allclose(ends[0], pa, atol=TOL)
    np.testing.assert_allclose(ends[1], pb, atol=TOL)


def test_the_viz_playback_ends_with_the_segment_of_the_last_sample():
    """``--viz``: live_view on a server draws the obstacle and, at every sample shown, the
    segment; the server keeps the last one, on Collision's witness points at q[-1]."""
    from stack.scenario import run
    from stack.viz.replay import live_view
    from stack.viz.server import start_server
    from stack.viz.window import close_viewer, connect

    log, setup = run(preset("obstacle-2dof").replace(duration=0.3))
    collision = setup.plant.collision
    with start_server() as server:
        live_view(setup.robot, setup.task, log, speed=4.0, zmq_url=server.zmq_url,
                  interactive=False, out=lambda *a: None, collision=collision)
        viewer = connect(server.zmq_url)
        try:
            html = viewer.static_html()
        finally:
            close_viewer(viewer)
    kept = {}
    for blob in re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', html):
        cmd = umsgpack.unpackb(base64.b64decode(blob))
        if cmd.get("type") == "set_transform":
            kept[cmd["path"]] = np.array(cmd["matrix"]).reshape(4, 4).T
    np.testing.assert_array_equal(kept["/meshcat/obstacles/sphere_1"][:3, 3], [0.7, 0.0, 0.4])
    d, _, pa, pb = collision.closest(log.q[-1])
    kind = "below" if d < collision.margin else "clear"
    ends = segment_ends(kept[f"/meshcat/arm_closest/{kind}"])
    np.testing.assert_allclose(ends[0], pa, atol=TOL)
    np.testing.assert_allclose(ends[1], pb, atol=TOL)
