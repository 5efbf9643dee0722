"""Analytic 2R IK and damped-least-squares IK, and every IK result inside the joint limits."""

import json

import numpy as np
import pytest
import report_model as ref
from conftest import planar_chain_urdf

import stack
from stack.cli.track import main
from stack.errors import InvalidArgument, NotConverged, Unreachable
from stack.kinematics import TwoLinkGeometry, ik_2r, ik_dls, into_limits
from stack.model.catalogue import GENERIC
from stack.reference import sample_reference
from stack.sim.runner import time_grid
from stack.task_space import TaskSpace
from stack.trajectories.registry import build_trajectory
from stack.trajectories.task import Circle


def test_geometry_read_off_the_model(two_link_task):
    geo = TwoLinkGeometry.from_task(two_link_task)
    assert (geo.a1, geo.a2) == pytest.approx((0.5, 0.4), abs=1e-14)
    assert (geo.offset1, geo.offset2) == pytest.approx((0, 0), abs=1e-14)


@pytest.mark.parametrize("elbow", [1, -1])
def test_ik_fk_round_trip_both_elbows(two_link_task, rng, elbow):
    geo = TwoLinkGeometry.from_task(two_link_task)
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 2)
        q[1] = elbow * rng.uniform(0.05, np.pi - 0.05)
        x = two_link_task.x(q)
        q_ik = geo.ik(x, elbow)
        np.testing.assert_allclose(two_link_task.x(q_ik), x, atol=1e-12)
        np.testing.assert_allclose(np.angle(np.exp(1j * (q_ik - q))), 0, atol=1e-9)
        assert np.sign(np.sin(q_ik[1])) == elbow


def test_report_ik2r_elbow():
    q = ik_2r(1.0, 1.0, 1.0, 1.0)  # the kinematics arm's start point
    np.testing.assert_allclose(ref.fk(q, 1.0, 1.0), [1, 1], atol=1e-14)
    np.testing.assert_allclose(q, [0, np.pi / 2], atol=1e-14)


@pytest.mark.parametrize("target", [(0.95, 0.0), (0.05, 0.05), (0.0, 0.0)])
def test_ik_outside_annulus_names_the_radii(target):
    with pytest.raises(Unreachable, match="reachable radii: 0.1 m to 0.9 m"):
        ik_2r(*target, 0.5, 0.4)


def test_bad_elbow():
    with pytest.raises(InvalidArgument, match="elbow"):
        ik_2r(0.5, 0.5, 0.5, 0.4, elbow=0)


def test_dls_converges_on_reachable_targets(rng, two_link_task, three_link):
    for task in (two_link_task, TaskSpace(three_link)):
        for _ in range(20):
            q = rng.uniform(-np.pi, np.pi, task.robot.nq)
            target = task.x(q)
            q_ik = ik_dls(task, target, tol=1e-10)
            assert np.linalg.norm(task.x(q_ik) - target) < 1e-10
    position = TaskSpace(three_link, "position")
    target = position.x([0.2, 0.3, 0.4])
    assert np.linalg.norm(position.x(ik_dls(position, target)) - target) < 1e-10


def test_dls_raises_on_unreachable(two_link_task):
    with pytest.raises(NotConverged, match="outside the workspace"):
        ik_dls(two_link_task, [1.2, 0.3], max_iter=100)


def test_dls_rejects_wrong_shape(two_link_task):
    with pytest.raises(InvalidArgument, match=r"shape \(3,\), expected \(2,\)"):
        ik_dls(two_link_task, [0.1, 0.2, 0.3])


def test_2r_ik_refuses_other_arms(three_link):
    with pytest.raises(InvalidArgument, match="use ik_dls"):
        TwoLinkGeometry.from_task(TaskSpace(three_link))


def test_ik_many_is_ik_row_by_row_and_names_the_first_unreachable_row(two_link_task):
    geometry = TwoLinkGeometry.from_task(two_link_task)
    rng = np.random.default_rng(5)
    radius = rng.uniform(0.15, 0.85, 50)
    angle = rng.uniform(-np.pi, np.pi, 50)
    x = np.column_stack((radius * np.cos(angle), radius * np.sin(angle)))
    for elbow in (1, -1):
        q = geometry.ik_many(x, elbow)
        for k in range(len(x)):
            np.testing.assert_allclose(q[k], geometry.ik(x[k], elbow), rtol=0, atol=1e-14)
            np.testing.assert_allclose(two_link_task.x(q[k]), x[k], rtol=0, atol=1e-14)
    x[17] = [1.0, 0.2]  # beyond a1 + a2 = 0.9 m
    x[30] = [0.0, 0.05]  # inside |a1 − a2| = 0.1 m
    with pytest.raises(Unreachable, match="reachable radii: 0.1 m to 0.9 m") as info:
        geometry.ik_many(x)
    assert info.value.index == 17


# ------------------------------------------------------- IK inside the joint limits (issue 26)
LIMIT = 3.1  # [rad]: the hand-written arm's limits, ±LIMIT (less than π: a real gap)


def chain_urdf(joints, lengths, plane="xz", name="arm") -> str:
    """A chain of links along x joined by ``joints``, rows (name, type, lower, upper): a
    revolute joint turns about the plane's normal (world −y for "xz", the report's plane;
    world z for "xy"), a prismatic one slides along x."""
    rpy = "1.5707963267948966 0 0" if plane == "xz" else "0 0 0"
    parts, parent = [], "base"
    for i, ((joint, kind, lower, upper), a) in enumerate(zip(joints, lengths)):
        origin = f'xyz="0 0 0" rpy="{rpy}"' if i == 0 else f'xyz="{lengths[i - 1]} 0 0"'
        axis = "1 0 0" if kind == "prismatic" else "0 0 1"
        limit = "" if kind == "continuous" else f'lower="{lower}" upper="{upper}" '
        parts.append(
            f'<joint name="{joint}" type="{kind}"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin {origin}/><axis xyz="{axis}"/><limit {limit}effort="50" velocity="5"/>'
            f'</joint><link name="l{i}"><inertial><origin xyz="{a / 2} 0 0"/>'
            f'<mass value="1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="{a * a / 12}" '
            f'iyz="0" izz="{a * a / 12}"/></inertial></link>'
        )
        parent = f"l{i}"
    parts.append(f'<joint name="tip_joint" type="fixed"><parent link="{parent}"/>'
                 f'<child link="tip"/><origin xyz="{lengths[-1]} 0 0"/></joint><link name="tip"/>')
    return f'<?xml version="1.0"?><robot name="{name}"><link name="base"/>{"".join(parts)}</robot>'


def three_limited_urdf(plane: str) -> str:
    """The issue's hand-written arm: 3 revolute joints j1..j3, limits ±3.1 rad."""
    joints = [(f"j{i}", "revolute", -LIMIT, LIMIT) for i in (1, 2, 3)]
    return chain_urdf(joints, [0.5, 0.4, 0.3], plane, f"arm3_{plane}")


@pytest.fixture(scope="module", params=["xz", "xy"])
def limited_arm(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / f"arm3_{request.param}.urdf"
    path.write_text(three_limited_urdf(request.param))
    return path


def inside(robot, q) -> bool:
    model = robot.model
    return bool(np.all((model.lowerPositionLimit <= q) & (q <= model.upperPositionLimit)))


def test_into_limits_shifts_revolute_angles_by_2pi_k_nearest_the_previous_sample(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(three_limited_urdf("xz"))
    model = stack.load_robot(path).model
    # the start: j3 at −4.24561 rad, 2π away from 2.03757 rad, inside ±3.1
    q = into_limits(model, [0.1, -0.2, -4.24561])
    np.testing.assert_allclose(q, [0.1, -0.2, -4.24561 + 2 * np.pi], rtol=0, atol=1e-15)
    # limits ±6.3 (the shared 3-link arm): 1 and 1 − 2π are both inside; the one nearest the
    # previous sample is taken
    (tmp_path / "wide.urdf").write_text(planar_chain_urdf([0.5, 0.4, 0.3], [1, 1, 1], "wide"))
    wide = stack.load_robot(tmp_path / "wide.urdf").model
    np.testing.assert_allclose(into_limits(wide, [1.0, 1.0, 1.0], [6.0, 0.0, -5.0]),
                               [1.0, 1.0, 1.0 - 2 * np.pi], rtol=0, atol=1e-15)
    # no angle 2πk away from 3.12 rad lies in [−3.1, 3.1]: refused, naming joint and limits
    with pytest.raises(Unreachable, match=r"'j2' at 3\.12 rad, outside its limits "
                                          r"\[-3\.1, 3\.1\] rad \(and so is every angle 2πk"):
        into_limits(model, [0.0, 3.12, 0.0])


def test_prismatic_joints_are_not_wrapped_and_continuous_ones_not_touched(tmp_path):
    joints = [("c1", "continuous", 0, 0), ("r2", "revolute", -1.0, 1.0),
              ("p3", "prismatic", 0.0, 0.5)]
    path = tmp_path / "mixed.urdf"
    path.write_text(chain_urdf(joints, [0.5, 0.4, 0.3], "xy", "mixed"))
    robot = stack.load_robot(path)
    assert (robot.nq, robot.nv) == (4, 3)  # the continuous joint: (cos, sin)
    c, s = np.cos(2.5), np.sin(2.5)
    q = into_limits(robot.model, [c, s, 0.5 + 2 * np.pi, 0.2])
    np.testing.assert_allclose(q, [c, s, 0.5, 0.2], rtol=0, atol=1e-14)
    with pytest.raises(Unreachable, match=r"'p3' at 0\.506 m, outside its limits \[0, 0\.5\] m$"):
        into_limits(robot.model, [c, s, 0.5, 0.506])
    with pytest.raises(Unreachable, match=r"'p3' at -6\.08319 m"):  # no 2π shift of a length
        into_limits(robot.model, [c, s, 0.5, 0.2 - 2 * np.pi])


def test_dls_refuses_a_target_reached_only_outside_the_limits(tmp_path):
    # both branches to (θ1, θ2) = (2, 0.3) put joint 1 beyond its upper limit 1 rad
    path = tmp_path / "narrow.urdf"
    path.write_text(chain_urdf([("s", "revolute", -1.0, 1.0), ("e", "revolute", -0.1, 2.5)],
                               [0.5, 0.4], "xz", "narrow"))
    task = TaskSpace(stack.load_robot(path))
    target = task.x([2.0, 0.3])
    with pytest.raises(Unreachable, match=r"only outside the joint limits .*'s' at [\d.]+ rad, "
                                          r"outside its limits \[-1, 1\] rad"):
        ik_dls(task, target)
    # TwoLinkGeometry.ik keeps the limits too
    with pytest.raises(Unreachable, match=r"'s' at 2 rad, outside its limits \[-1, 1\]"):
        TwoLinkGeometry.from_task(task).ik(target)


def reachable_targets(robot, task, n, rng):
    """Tasks coordinates of n configurations drawn inside the joint limits."""
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    return [task.x(rng.uniform(lo, hi)) for _ in range(n)]


@pytest.mark.parametrize("arm", ["two_link", "ur5", "panda", "arm3"])
def test_ik_on_random_reachable_targets_lies_inside_the_limits(arm, tmp_path):
    if arm == "arm3":
        (tmp_path / "arm3.urdf").write_text(three_limited_urdf("xz"))
        robot = stack.load_robot(tmp_path / "arm3.urdf")
    else:
        robot = stack.load_robot(arm)
    task = TaskSpace(robot)
    rng = np.random.default_rng(26)
    solvers = [lambda x, q: ik_dls(task, x, q)]
    if arm == "two_link":
        geometry = TwoLinkGeometry.from_task(task)
        solvers += [lambda x, q: geometry.ik(x, 1), lambda x, q: geometry.ik(x, -1)]
    for x in reachable_targets(robot, task, 30, rng):
        seed = rng.uniform(robot.model.lowerPositionLimit, robot.model.upperPositionLimit)
        for solve in solvers:
            q = solve(x, seed)
            assert inside(robot, q), (arm, q)
            assert np.linalg.norm(task.x(q) - x) < 1e-9


def assert_no_jumps(t, reference):
    """No row of the joint reference moves more than its own speed × dt (plus the dt²·a a
    speed changing within the step adds): a 2π jump would break this by ~2π."""
    dt = np.diff(t)[:, None]
    speed = np.maximum(np.abs(reference.v[1:]), np.abs(reference.v[:-1]))
    accel = np.maximum(np.abs(reference.a[1:]), np.abs(reference.a[:-1]))
    assert np.all(np.abs(np.diff(reference.q, axis=0)) <= speed * dt + accel * dt**2 + 1e-12)


def test_the_default_task_reference_stays_inside_the_limits_and_continuous(limited_arm):
    robot = stack.load_robot(limited_arm)
    task = TaskSpace(robot)
    assert robot.model.upperPositionLimit == pytest.approx([LIMIT] * 3)
    circle = build_trajectory("circle", robot, task, {}, GENERIC)
    t = time_grid(30.0, 0.01)  # the run's defaults
    reference = sample_reference(t, circle, "task", robot, task)
    # the failure was its start: j3 at −4.24561 rad
    assert inside(robot, reference.q[0]) and all(inside(robot, q) for q in reference.q)
    np.testing.assert_allclose([task.x(q) for q in reference.q[::100]], reference.x[::100],
                               rtol=0, atol=1e-9)
    assert_no_jumps(t, reference)


def test_a_reference_fitting_the_limits_only_shifted_by_2pi_is_shifted(two_link):
    # θ1 turns clockwise about the base at 1 rad/s for 8 s: from about −0.8 rad to −8.8 rad,
    # inside [−2π, 2π] only with 2π added to every sample (home is 0: its nearest shift, none,
    # would leave the limits at t ≈ 5.5 s)
    task = TaskSpace(two_link)
    circle = Circle([0.0, 0.0], 0.6, -1.0)
    t = time_grid(8.0, 0.01)
    reference = sample_reference(t, circle, "task", two_link, task)
    raw = np.unwrap(TwoLinkGeometry.from_task(task).ik_many(reference.x), axis=0)
    np.testing.assert_allclose(reference.q, raw + [2 * np.pi, 0], rtol=0, atol=1e-12)
    assert all(inside(two_link, q) for q in reference.q)
    assert_no_jumps(t, reference)
    # 15 s sweep 15 rad, more than the 4π the limits span: refused before the run, naming
    # the first sample outside them (from the start nearest home)
    t = time_grid(15.0, 0.01)
    raw = np.unwrap(TwoLinkGeometry.from_task(task).ik_many(circle.sample_many(t).value), axis=0)
    leaves = t[np.argmax(raw[:, 0] < -2 * np.pi - 1e-9)]
    assert 5 < leaves < 6
    name = two_link.joint_names[0]
    with pytest.raises(Unreachable, match=rf"leaves the joint limits at t = {leaves:.6g} s: "
                                          rf"'{name}' at -6\.2\d+ rad, outside its limits "
                                          r"\[-6\.28319, 6\.28319\] rad, and no 2π shift"):
        sample_reference(t, circle, "task", two_link, task)


def test_dls_reference_that_leaves_the_limits_later_is_refused_before_the_run(tmp_path):
    # a redundant arm continued by DLS: a circle about the base turns every joint's sum by
    # more than the ±3.1 rad of j1 allow
    path = tmp_path / "arm3.urdf"
    path.write_text(three_limited_urdf("xz"))
    robot = stack.load_robot(path)
    task = TaskSpace(robot)
    t = time_grid(12.0, 0.01)
    with pytest.raises(Unreachable, match=r"leaves the joint limits at t = [\d.]+ s: 'j\d' at "
                                          r"-?[\d.]+ rad, outside its limits \[-3\.1, 3\.1\]"):
        sample_reference(t, Circle([0.0, 0.0], 0.8, 1.0), "task", robot, task)


TRACKS = {"task": 1e-3, "joint": 5e-3}  # [m], [rad]: 5 to 7 times the RMS these runs have


@pytest.mark.parametrize("space", ["task", "joint"])
def test_the_hand_written_arm_runs_and_tracks_with_no_flags(limited_arm, space, tmp_path):
    out = tmp_path / "run"
    assert main(["--urdf", str(limited_arm), "--space", space, "--out", str(out),
                 "--no-plot", "--quiet"]) == 0
    metrics = json.loads((out / "summary.json").read_text())["metrics"]
    assert metrics[space]["rms"] < TRACKS[space], metrics
    log = np.load(out / "log.npz")
    robot = stack.load_robot(limited_arm)
    assert all(inside(robot, q) for q in log["q_ref"])  # the reference the law was given
    # … and the plant, over the whole run: with the null-space posture towards the fixed,
    # singular home q = 0, the task run tracked (0.18 mm) but j3 wound to 4.35 rad, 10.4 s
    # beyond its limit (by up to 1.25 rad); an unknown arm's posture now follows the
    # reference's joints, so the plant keeps them (measured |q − q_ref| ≤ 7.6 mrad)
    assert metrics["limits"]["position"]["time_beyond"] == 0, metrics["limits"]
    assert all(inside(robot, q) for q in log["q"])
    if space == "task":
        assert metrics["task"]["rms"] < 3.6e-4  # [m]: 2× the 0.18 mm; measured 0.138, 0.127
        assert np.abs(log["q"] - log["q_ref"]).max() < 0.03  # [rad]


def test_task_waypoints_and_live_targets_are_solved_inside_the_limits(tmp_path):
    from stack.live.session import LiveSession
    from stack.scenario import Scenario, build
    from stack.trajectories.waypoints import joint_waypoints

    path = tmp_path / "arm3.urdf"
    path.write_text(three_limited_urdf("xz"))
    # the case: from the stretched home q = 0 (singular: the first start does not
    # converge) the first restart of the damped IK reaches (0.9, 0) m with j3 at −4.33654 rad;
    # the rule gives the angle 2π away, inside ±3.1 rad
    robot = stack.load_robot(path)
    task = TaskSpace(robot)
    raw = ik_dls(task, [0.9, 0.0], restarts=2, within_limits=False)
    assert raw[2] == pytest.approx(-4.33654, abs=1e-5)
    np.testing.assert_allclose(ik_dls(task, [0.9, 0.0], restarts=2), raw + [0, 0, 2 * np.pi],
                               rtol=0, atol=1e-12)
    session = LiveSession(build(Scenario(robot=str(path), space="task", duration=0.5)))
    event = session.set_target([0.9, 0.0])
    assert event.accepted, event
    q_target = session.reference.q_target
    assert inside(robot, q_target)
    np.testing.assert_allclose(task.x(q_target), [0.9, 0.0], rtol=0, atol=1e-8)
    # task waypoints, each IK continued from the previous one: the second's continued angle
    # j3 ≈ 3.371 rad is past 3.1 rad; it is taken 2π away
    robot = stack.load_robot(path, home=[0.065, -0.912, 1.947])
    task = TaskSpace(robot)
    points = [task.x([0.2, -0.8, 2.6]), task.x([0.3, -1.0, 3.5])]
    q1 = ik_dls(task, points[0], robot.home, restarts=0)
    continued = ik_dls(task, points[1], q1, restarts=0, within_limits=False)
    assert continued[2] > LIMIT
    q = joint_waypoints(task, points)
    np.testing.assert_allclose(q, [q1, continued - [0, 0, 2 * np.pi]], rtol=0, atol=1e-12)
    assert all(inside(robot, qq) for qq in q)
