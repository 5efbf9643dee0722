"""Collision geometry, distances and their Jacobians (stack.collision): closed forms, finite
differences, the pairs' rules, the bad inputs, and the runs' collision record recomputed with
coal on its own."""

import json
import subprocess
import sys

import coal
import numpy as np
import pinocchio as pin
import pytest

from stack.collision.distance import Collision, witness_wrench, witness_wrenches
from stack.collision.geometry import arm_geometry, srdf_path
from stack.collision.obstacles import load_scene, obstacles_of, parse_obstacle
from stack.errors import InvalidArgument
from stack.model.robot import load_robot
from stack.presets import preset
from stack.scenario import Scenario, run

OBSTACLES_2DOF = ["sphere:0.7,0,0.4,0.05", "box:0.2,0,0.7,0.1,0.2,0.05,0.3,0.2,0.1",
                  "capsule:0.6,0,-0.3,0.03,0.2,1.0,0.4,0"]
OBSTACLES_PANDA = ["sphere:0.4,0,0.5,0.05", "box:0.3,0.2,0.3,0.1,0.2,0.05,0.3,0.2,0.1",
                   "capsule:0.3,-0.2,0.5,0.03,0.2,1.0,0,0"]


@pytest.fixture(scope="module")
def two_link():
    return load_robot("two_link")


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def _tight(c: Collision) -> Collision:
    for request in c.gdata.distanceRequests:
        request.gjk_tolerance = request.epa_tolerance = 1e-13
    return c


@pytest.mark.parametrize("arm,obstacles,spread", [("two_link", OBSTACLES_2DOF, 1.0),
                                                   ("panda", OBSTACLES_PANDA, 0.3)])
def test_the_distance_jacobian_is_the_derivative_of_the_distance(arm, obstacles, spread,
                                                                 request):
    """J_d v against central differences of coal's distances along random v, every pair type
    (sphere, box, capsule, cylinder, convex hull, and penetrating pairs), to 1e-6 m/s."""
    robot = request.getfixturevalue(arm)
    c = _tight(Collision(robot, obstacles_of(obstacles)))
    rng = np.random.default_rng(1)
    h, worst, kinds, penetrating = 1e-6, 0.0, set(), 0
    for _ in range(25):
        q = robot.home + rng.normal(0, spread, robot.nv)
        v = rng.normal(size=robot.nv)
        d, J = c.jacobian(q)
        fd = (c.distances(q + h * v) - c.distances(q - h * v)) / (2 * h)
        worst = max(worst, float(np.abs(fd - J @ v).max()))
        penetrating += int(np.count_nonzero(d < 0))
    for i, j in c.pairs:
        kinds |= {type(c.geom.geometryObjects[k].geometry).__name__ for k in (i, j)}
    assert worst < 1e-6
    assert penetrating > 0  # the signed (EPA) side is covered too
    expected = {"Sphere", "Box", "Capsule"} | ({"Convex"} if arm == "panda" else {"Cylinder"})
    assert expected <= kinds, kinds


def test_the_jacobian_on_the_meshes_themselves(panda):
    """The meshes' own trees (hulls=False, unsigned distances) have the same Jacobian rule."""
    c = _tight(Collision(panda, obstacles_of(OBSTACLES_PANDA[:1]), hulls=False))
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(5):
        q = panda.home + rng.normal(0, 0.2, panda.nv)
        v = rng.normal(size=panda.nv)
        d, J = c.jacobian(q)
        fd = (c.distances(q + 1e-6 * v) - c.distances(q - 1e-6 * v)) / 2e-6
        apart = d > 1e-3
        worst = max(worst, float(np.abs(fd - J @ v)[apart].max()))
    assert worst < 1e-6


def test_two_spheres_closed_form(two_link):
    """The tip sphere (r = 0.03 m) and a sphere obstacle: d = |p_tip − c| − 0.03 − R, signed,
    and the normal is the unit vector between the centres."""
    c = Collision(two_link, obstacles_of(["sphere:0.7,0,0.4,0.05"]))
    k = c.names.index(("tip_0", "sphere_1"))
    for q in ([0.3, 0.4], [0.9, -1.2], [np.arctan2(0.4, 0.7) - 0.3, 0.6]):
        tip = two_link.frame_position(np.array(q), "tip")
        centre = np.array([0.7, 0, 0.4])
        rows = c.rows(np.array(q), np.inf)
        assert rows.d[k] == pytest.approx(np.linalg.norm(centre - tip) - 0.08, abs=1e-12)
        assert rows.n[k] == pytest.approx((centre - tip) / np.linalg.norm(centre - tip),
                                          abs=1e-9)
    # the tip inside the sphere: a penetration of 0.08 − |p_tip − c|
    q = np.array([0.0, 0.0])
    shifted = Collision(two_link, obstacles_of(["sphere:0.92,0,0.01,0.05"]))
    k = shifted.names.index(("tip_0", "sphere_1"))
    assert shifted.distances(q)[k] == pytest.approx(np.hypot(0.02, 0.01) - 0.08, abs=1e-9)


def test_the_self_pairs(two_link, panda):
    """Panda: the pairs that move, less those panda.srdf disables (44 of 91); the 2-link arm,
    no SRDF: the base against link 2 and the tip (its other pairs are adjacent or on one
    joint)."""
    assert srdf_path(panda).name == "panda.srdf"
    assert srdf_path(two_link) is None
    c = Collision(panda)
    assert c.n_pairs == 44 and "panda.srdf" in c.rule
    for a, b in c.joints:
        assert a != b and panda.model.parents[a] != b and panda.model.parents[b] != a
    names = {frozenset(p) for p in c.names}
    assert frozenset(("panda_link2_0", "panda_link5_0")) in names  # not disabled
    assert frozenset(("panda_link3_0", "panda_link5_0")) not in names  # "Never" in the SRDF
    assert Collision(two_link).names == [("base_0", "link2_0"), ("base_0", "tip_0")]


def test_hulls_contain_their_meshes(panda):
    """Each convex hull holds every vertex of its mesh, so a distance to it is never larger."""
    hulls, meshes = arm_geometry(panda), arm_geometry(panda, hulls=False)
    for hull, mesh in zip(hulls.geometryObjects, meshes.geometryObjects):
        if not isinstance(mesh.geometry, coal.BVHModelBase):
            continue
        assert isinstance(hull.geometry, coal.Convex)
        points = np.array(hull.geometry.points())
        assert len(points) <= mesh.geometry.num_vertices
        c = points.mean(axis=0)
        # every hull vertex is a mesh vertex: the hull is the mesh's (not larger)
        vertices = np.array(mesh.geometry.vertices())
        assert np.min(np.linalg.norm(vertices[None] - points[:, None], axis=2), axis=1).max() \
            < 1e-9
        assert np.isfinite(c).all()
    c_hull = Collision(panda, obstacles_of(OBSTACLES_PANDA[:1]))
    c_mesh = Collision(panda, obstacles_of(OBSTACLES_PANDA[:1]), hulls=False)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = panda.home + rng.normal(0, 0.2, panda.nv)
        d_mesh = c_mesh.distances(q)
        assert np.all(c_hull.distances(q)[d_mesh > 0] <= d_mesh[d_mesh > 0] + 1e-9)


def test_obstacle_forms():
    box = parse_obstacle("box:1,2,3,0.1,0.2,0.3,0,0,1.5707963267948966", 4)
    assert box.name == "box_4" and box.size == (0.1, 0.2, 0.3)
    assert box.placement.rotation @ [1, 0, 0] == pytest.approx([0, 1, 0], abs=1e-12)
    cap = parse_obstacle("capsule:0,0,1,0.05,0.3")
    assert (cap.geometry().radius, cap.geometry().halfLength) == (0.05, 0.15)
    assert parse_obstacle("sphere:0,0,1,0.2").geometry().radius == 0.2


@pytest.mark.parametrize("text,said", [
    ("cylinder:0,0,1,0.1,0.2", "unknown shape 'cylinder'"),
    ("sphere:0,0,1", "takes 4 numbers, got 3"),
    ("box:0,0,1,0.1,0.1,0.1,0", "takes 6 or 9 numbers, got 7"),
    ("sphere:0,0,1,-0.1", "radius must be positive"),
    ("box:0,0,1,0.1,0,0.1", "sx, sy, sz must be positive"),
    ("sphere:nan,0,1,0.1", "must be finite"),
    ("sphere:0,0,one,0.1", "are not numbers"),
])
def test_bad_obstacles_say_the_valid_forms(text, said):
    with pytest.raises(InvalidArgument) as err:
        parse_obstacle(text)
    message = str(err.value)
    assert said in message and "sphere:X,Y,Z,R" in message and "\n" not in message


def test_scene_files(tmp_path, two_link):
    scene = {"obstacles": [
        {"shape": "sphere", "position": [0.7, 0, 0.4], "radius": 0.05},
        {"shape": "box", "position": [0.2, 0, 0.7], "size": [0.1, 0.2, 0.05],
         "rpy": [0.3, 0.2, 0.1]},
        {"shape": "capsule", "position": [0.6, 0, -0.3], "radius": 0.03, "length": 0.2,
         "rpy": [1.0, 0.4, 0], "name": "pipe"}]}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    from_file = Collision(two_link, load_scene(path))
    from_flags = Collision(two_link, obstacles_of(OBSTACLES_2DOF))
    q = np.array([0.4, -0.3])
    assert from_file.distances(q) == pytest.approx(from_flags.distances(q), abs=1e-12)
    assert from_file.names[-1] == ("tip_0", "pipe")
    bad = {"not json": "{obstacles: [", "NaN": '{"obstacles": [{"shape": "sphere", '
           '"position": [NaN, 0, 0], "radius": 0.1}]}',
           "key": '{"obstacles": [{"shape": "sphere", "position": [0, 0, 0], "size": 1}]}',
           "top": '[{"shape": "sphere"}]'}
    for name, text in bad.items():
        p = tmp_path / f"{name}.json"
        p.write_text(text)
        with pytest.raises(InvalidArgument) as err:
            load_scene(p)
        assert "\n" not in str(err.value) and '"obstacles"' in str(err.value), name
    with pytest.raises(InvalidArgument, match="cannot be read"):
        load_scene(tmp_path / "missing.json")


def _track(*args, tmp_path):
    return subprocess.run([sys.executable, "scripts/track.py", *args, "--no-plot", "--quiet",
                           "--out", str(tmp_path / "run")], capture_output=True, text=True,
                          timeout=300)


@pytest.mark.parametrize("args,said", [
    (["--obstacle", "torus:0,0,1,0.1"], "unknown shape 'torus'"),
    (["--obstacle", "sphere:0,0,1,-0.2"], "radius must be positive"),
    (["--scene", "/nonexistent/scene.json"], "cannot be read"),
    (["--robot", "two_link_unit", "--obstacle", "sphere:1,0,1,0.1"], "no collision geometry"),
    (["--obstacle", "sphere:0,0,-0.02,0.05"], "overlaps the arm's base 'base_0'"),
    (["--obstacle", "sphere:0.5,0,0.05,0.1", "--q0", "0,0"], "the start q0 is in collision"),
    (["--safety-margin", "-1"], "--safety-margin '-1'"),
])
def test_bad_scenes_exit_2_with_one_line(args, said, tmp_path):
    done = _track(*args, "--duration", "0.1", tmp_path=tmp_path)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and said in lines[0], done.stderr


def _coal_min_distances(robot, Q, obstacles, pair_names):
    """The smallest distance over the named pairs at each q, by coal alone: the URDF's
    collision geometry rebuilt by Pinocchio, each mesh's hull by coal, the obstacles as coal
    shapes, and coal.distance on the placed shapes."""
    from stack.model.urdf_meshes import confined_xml

    xml = confined_xml(robot.urdf_xml, robot.urdf_path.parent, robot.package_dirs)
    geom = pin.buildGeomFromUrdfString(robot._full_model, xml, pin.GeometryType.COLLISION,
                                       package_dirs=[])
    if robot._locked_joint_ids:
        _, geom = pin.buildReducedModel(robot._full_model, geom, robot._locked_joint_ids,
                                        robot._q_locked)
    shapes, frames = {}, {}
    for obj in geom.geometryObjects:
        shape = obj.geometry
        if isinstance(shape, coal.BVHModelBase):
            shape.buildConvexHull(True, "Qt")
            shape = shape.convex
        shapes[obj.name] = (shape, obj.parentJoint, obj.placement)
    for ob in obstacles:
        shapes[ob["name"]] = ({"sphere": lambda o: coal.Sphere(o["radius"])}[ob["shape"]](ob),
                              0, pin.SE3(np.eye(3), np.array(ob["position"])))
    data = robot.model.createData()
    request = coal.DistanceRequest()
    request.gjk_tolerance = request.epa_tolerance = 1e-12
    out = np.empty(len(Q))
    for i, q in enumerate(Q):
        pin.forwardKinematics(robot.model, data, q)
        for name, (_shape, joint, placement) in shapes.items():
            frames[name] = data.oMi[joint] * placement if joint else placement
        best = np.inf
        for a, b in pair_names:
            result = coal.DistanceResult()
            Ta = coal.Transform3s(frames[a].rotation, frames[a].translation)
            Tb = coal.Transform3s(frames[b].rotation, frames[b].translation)
            coal.distance(shapes[a][0], Ta, shapes[b][0], Tb, request, result)
            best = min(best, result.min_distance)
        out[i] = best
    return out


def test_operational_space_runs_into_the_sphere_and_coal_agrees(panda, tmp_path):
    """obstacle-panda-circle: operational-space control penetrates the sphere (39.5 mm deep,
    its fingers); the logged d_min is coal's own distance at the logged q to 1e-9 m."""
    log, setup = run(preset("obstacle-panda-circle"))
    m = log.metrics()["collision"]
    hit = m["penetration"]
    assert hit is not None and 0.03 < hit["depth"] < 0.05
    assert "sphere_1" in hit["pair"]
    d_min = log.extra["d_min"]
    assert m["time_below_margin"] == pytest.approx(np.count_nonzero(d_min < 0.01) * log.dt)
    assert m["time_in_contact"] == pytest.approx(np.count_nonzero(d_min <= 0) * log.dt)
    assert hit["depth"] == pytest.approx(-d_min.min(), abs=0)
    settings = setup.settings["collision"]
    names = [tuple(p) for p in settings["pair_names"]]
    rows = np.arange(0, len(log.t), 7)
    recomputed = _coal_min_distances(panda, log.q[rows], settings["obstacles"], names)
    assert np.abs(recomputed - d_min[rows]).max() < 1e-9
    # the witness points are d_min apart (p_b − p_a = d n, |n| = 1)
    w = log.extra["d_witness"]
    assert np.linalg.norm(w[:, 3:] - w[:, :3], axis=1) == pytest.approx(np.abs(d_min),
                                                                        abs=1e-9)
    # the files: d_min per step in log.npz, metrics.collision in summary.json
    log.save(tmp_path)
    with np.load(tmp_path / "log.npz") as npz:
        assert npz["d_min"].shape == (len(log.t),) and np.array_equal(npz["d_min"], d_min)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["metrics"]["collision"]["penetration"]["depth"] == hit["depth"]


def test_a_thinned_run_keeps_every_steps_collision_metrics():
    scenario = preset("obstacle-2dof").replace(duration=10.0)
    full, _ = run(scenario)
    thin, _ = run(scenario.replace(log_every=7))
    assert thin.metrics()["collision"] == full.metrics()["collision"]
    kept = np.searchsorted(full.t, thin.t)
    assert np.array_equal(thin.extra["d_min"], full.extra["d_min"][kept])


def test_computed_torque_folds_the_panda_onto_itself(tmp_path):
    """self-collision-panda: the fingers reach link 1 (the pair named in the summary line)."""
    done = _track("--preset", "self-collision-panda", tmp_path=tmp_path)
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    hit = summary["metrics"]["collision"]["penetration"]
    assert hit["pair"][0] == "panda_link1_0" and "finger" in hit["pair"][1]
    assert hit["depth"] > 0.02
    loud = subprocess.run([sys.executable, "scripts/track.py", "--preset",
                           "self-collision-panda", "--no-plot", "--out",
                           str(tmp_path / "loud")], capture_output=True, text=True, timeout=300)
    assert "collision: PENETRATED" in loud.stdout and "panda_link1_0" in loud.stdout


def test_runs_without_collision_flags_check_nothing():
    log, setup = run(Scenario(duration=0.5))
    assert setup.plant.collision is None and setup.settings["collision"] is None
    assert "collision" not in log.metrics() and not (log.extra or {})


def test_one_witness_wrench_is_the_vectorised_ones_row():
    """witness_wrench (one point, scalars: the mpc residual's rows) equals witness_wrenches
    (many points: Collision.rows) and [n; p × n] by NumPy's cross, to rounding."""
    rng = np.random.default_rng(7)
    ends, n = rng.normal(size=(2, 5, 3)), rng.normal(size=(5, 3))
    many = witness_wrenches(ends, n)
    for side in range(2):
        for k in range(5):
            one = witness_wrench(ends[side, k], n[k])
            assert np.abs(one - many[side, k]).max() < 1e-15
            assert np.abs(one[3:] - np.cross(ends[side, k], n[k])).max() < 1e-15
