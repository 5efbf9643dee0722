"""The catalogued example-robot-data arms: loading, dynamics, home posture, defaults, meshes."""

import importlib.metadata
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import stack
from stack.errors import MeshNotFound, RobotLoadError, UnknownRobot
from stack.kinematics import ik_dls
from stack.model import catalogue
from stack.model.catalogue import ARMS, ERD, arm_spec, list_arms, package_dirs, urdf_path
from stack.model.urdf_meshes import mesh_uris, resolve_mesh_uri
from stack.task_space import TaskSpace

DOF = {"ur3": 6, "ur5": 6, "ur10": 6, "panda": 7, "xarm7": 7, "z1": 6, "so101": 5}
EE = {
    "ur3": "tool0",
    "ur5": "tool0",
    "ur10": "tool0",
    "panda": "panda_hand_tcp",
    "xarm7": "link_eef",
    "z1": "gripperMover",
    "so101": "gripper_frame_link",
}
LOCKED = {
    "panda": ("panda_finger_joint1", "panda_finger_joint2"),
    "z1": ("jointGripper",),
    "so101": ("gripper",),
}
HOME_MARGIN = 0.2  # [rad] home at least this far inside every joint limit
SIGMA_MIN = 0.05  # [m/rad] smallest singular value of the position Jacobian at home
CIRCLE_SIGMA_MIN = 0.03  # [m/rad] the same along the default circle
SINE_MARGIN = 0.1  # [rad] the default joint sine stays this far inside the limits


@pytest.fixture(scope="module", params=sorted(DOF))
def arm(request):
    """Each catalogued example-robot-data arm, loaded once for this module."""
    return stack.load_robot(request.param)


def _lo_hi(robot):
    return robot.q_lower, robot.q_upper


def _random_states(robot, rng, n=20):
    lo, hi = _lo_hi(robot)
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    for _ in range(n):
        q = rng.uniform(lo, hi)
        yield q, rng.normal(size=robot.nv), rng.normal(size=robot.nv)


# ------------------------------------------------------------------------ the catalogue
def test_the_catalogue_holds_the_seven_arms_and_the_shipped_ones():
    assert set(DOF) | {"two_link", "two_link_unit"} == set(ARMS)
    for name in DOF:
        spec = arm_spec(name)
        assert spec.source == ERD and spec.task == "position"
        assert DOF[name] == len(spec.home)
        assert spec.ee_frame == EE[name]
        assert spec.locked_joints == LOCKED.get(name, ())
    with pytest.raises(UnknownRobot, match="ur5"):
        arm_spec("ur6")


def test_list_arms():
    rows = {row[0]: row for row in list_arms()}
    assert list(rows) == list(ARMS)
    assert rows["two_link"][1:3] == (2, "tip")
    for name, dof in DOF.items():
        assert rows[name][1:3] == (dof, EE[name])
        assert rows[name][3] == ARMS[name].description != ""


@pytest.mark.parametrize("name", list(ARMS))
def test_list_arms_dof_is_the_loaded_models_nv(name):
    # list_arms reads the catalogue only (each arm's home after locking), not the models
    assert ARMS[name].home is not None
    assert dict((row[0], row[1]) for row in list_arms())[name] == stack.load_robot(name).nv


def test_files_come_from_the_installed_distribution():
    dist = importlib.metadata.distribution(ERD)
    share = catalogue.erd_share_dir()
    assert (share / ERD / "robots").is_dir() and share.name == "share"
    listed = {Path(dist.locate_file(f)).resolve() for f in dist.files if str(f).endswith(".urdf")}
    for name in DOF:
        spec = arm_spec(name)
        assert urdf_path(spec) == share / ERD / spec.urdf
        assert urdf_path(spec).resolve() in listed
        assert package_dirs(spec) == [share]
    assert package_dirs(arm_spec("two_link")) == []
    assert urdf_path(arm_spec("two_link")).name == "two_link.urdf"


def test_missing_example_robot_data_is_a_clear_error(monkeypatch):
    def not_installed(name):
        raise importlib.metadata.PackageNotFoundError(name)

    catalogue.erd_share_dir.cache_clear()
    monkeypatch.setattr(importlib.metadata, "distribution", not_installed)
    try:
        with pytest.raises(RobotLoadError, match="example-robot-data.*not installed.*pip install"):
            stack.load_robot("ur5")
        assert stack.load_robot("two_link").nv == 2  # the shipped arms do not need it
    finally:
        catalogue.erd_share_dir.cache_clear()


# ------------------------------------------------------------------------ each arm
def test_loads_with_the_right_dof_and_frame(arm):
    name = arm.name
    assert arm.nq == arm.nv == DOF[name]
    assert arm.model.existFrame(EE[name]) and arm.ee_frame == EE[name]
    assert arm.task_kind == "position"
    assert not set(LOCKED.get(name, ())) & set(arm.joint_names)
    assert not [f for f in arm.findings if f.level == "error"], arm.findings
    assert arm.gravity_enabled


def test_dynamics_identities(arm):
    rng = np.random.default_rng(7)
    model, data = arm.model, arm.model.createData()
    for q, v, a in _random_states(arm, rng):
        M = arm.mass_matrix(q)
        n = arm.nonlinear_effects(q, v)
        tau = arm.inverse_dynamics(q, v, a)
        assert np.linalg.norm(tau - (M @ a + n)) <= 1e-8 * max(1.0, np.linalg.norm(tau))
        tau2 = rng.normal(size=arm.nv) * arm.effort_limit
        acc = arm.forward_dynamics(q, v, tau2)
        expected = np.linalg.solve(M, tau2 - n)
        assert np.linalg.norm(acc - expected) <= 1e-8 * max(1.0, np.linalg.norm(expected))
        # M from RNEA columns (independent of CRBA): symmetric, equal to CRBA, positive definite
        g = pin.rnea(model, data, q, np.zeros(arm.nv), np.zeros(arm.nv))
        M_rnea = np.column_stack(
            [pin.rnea(model, data, q, np.zeros(arm.nv), e) - g for e in np.eye(arm.nv)]
        )
        scale = np.abs(M).max()
        assert np.abs(M_rnea - M_rnea.T).max() <= 1e-9 * scale
        assert np.abs(M_rnea - M).max() <= 1e-9 * scale
        assert np.linalg.eigvalsh(M).min() > 0


def test_home_is_inside_the_limits_and_not_singular(arm):
    lo, hi = _lo_hi(arm)
    home = arm.home
    assert np.all(home - lo >= HOME_MARGIN) and np.all(hi - home >= HOME_MARGIN)
    J = TaskSpace(arm, "position").jacobian(home)
    assert J.shape == (3, DOF[arm.name])
    assert np.linalg.svd(J, compute_uv=False).min() > SIGMA_MIN


def test_default_gains_are_critically_damped(arm):
    defaults = ARMS[arm.name].defaults
    for kp, kd in (defaults.joint_gains, defaults.task_gains, defaults.posture_gains):
        assert kp > 0
        assert kd == pytest.approx(2 * np.sqrt(kp), rel=1e-12)  # s² + kd s + kp: double root
    assert defaults.posture_gains[0] < defaults.joint_gains[0]


def test_default_sine_stays_inside_the_limits(arm):
    amp = np.asarray(ARMS[arm.name].defaults.sine_amplitude)
    lo, hi = _lo_hi(arm)
    assert amp.shape == (arm.nv,) and np.all(amp > 0)
    assert np.all(arm.home - amp - lo >= SINE_MARGIN) and np.all(hi - arm.home - amp >= SINE_MARGIN)


def test_default_circle_is_reachable_inside_the_limits(arm):
    """The circle centred on the home end-effector position, normal to circle_normal."""
    defaults = ARMS[arm.name].defaults
    radius, normal = defaults.circle_radius, np.asarray(defaults.circle_normal)
    assert normal.shape == (3,) and np.linalg.norm(normal) == pytest.approx(1.0)
    assert radius > 0
    task = TaskSpace(arm, "position")
    centre = task.x(arm.home)
    assert centre[0] > 0.15  # in front of the base
    u = np.cross(normal, [0.0, 0.0, 1.0])
    u = u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-9 else np.array([0.0, 1.0, 0.0])
    w = np.cross(normal, u)
    lo, hi = _lo_hi(arm)
    q = arm.home
    for theta in np.linspace(0.0, 2 * np.pi, 25):
        target = centre + radius * (np.cos(theta) * u + np.sin(theta) * w)
        q = ik_dls(task, target, q0=q, restarts=0, tol=1e-9)
        assert np.linalg.norm(task.x(q) - target) < 1e-8
        assert np.all(q > lo) and np.all(q < hi)
        assert np.linalg.svd(task.jacobian(q), compute_uv=False).min() > CIRCLE_SIGMA_MIN


def test_meshes_resolve_and_build(arm):
    spec = ARMS[arm.name]
    uris = mesh_uris(arm.urdf_xml)
    assert uris and all(resolve_mesh_uri(u, arm.urdf_path.parent, package_dirs(spec)) for u in uris)
    geom = arm.visual_model
    visual_meshes = sum(
        1 for v in ET.fromstring(arm.urdf_xml).iter("visual") if v.find("geometry/mesh") is not None
    )
    assert geom.ngeoms >= visual_meshes > 0
    paths = [Path(g.meshPath) for g in geom.geometryObjects if g.meshPath]
    assert len(paths) == visual_meshes
    assert all(p.is_file() for p in paths)


# ------------------------------------------------------------------------ URDF by path
def _copy_arm(tmp_path, name="xarm7", package="fake_arm"):
    """The arm's URDF and the meshes it names, under tmp_path/package, with URIs rewritten."""
    spec = arm_spec(name)
    xml = urdf_path(spec).read_text()
    share = package_dirs(spec)
    prefix = f"package://{ERD}/{Path(spec.urdf).parts[0]}/{Path(spec.urdf).parts[1]}/"
    root = tmp_path / package
    for uri in set(mesh_uris(xml)):
        assert uri.startswith(prefix)
        target = root / uri[len(prefix) :]
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(resolve_mesh_uri(uri, Path("."), share), target)
    (root / "urdf").mkdir()
    path = root / "urdf" / f"{name}.urdf"
    path.write_text(xml.replace(prefix, f"package://{package}/"))
    return path


def test_urdf_by_path_with_its_own_package_loads_its_meshes(tmp_path):
    path = _copy_arm(tmp_path)
    robot = stack.load_robot(path, package_dirs=[tmp_path])
    assert robot.nv == 7 and robot.name == "xarm7"
    assert not [f for f in robot.findings if f.level == "error"]
    paths = [Path(g.meshPath) for g in robot.visual_model.geometryObjects]
    assert len(paths) == 8
    assert all(p.is_file() and tmp_path in p.parents for p in paths)


def test_wrong_package_dir_names_the_unresolved_uri(tmp_path):
    path = _copy_arm(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    with pytest.raises(MeshNotFound, match=r"package://fake_arm/meshes/xarm7/visual/\w+\.stl"):
        stack.load_robot(path, package_dirs=[elsewhere])
    robot = stack.load_robot(path, package_dirs=[elsewhere], require_meshes=False)
    errors = [f.message for f in robot.findings if f.level == "error"]
    assert len(errors) == 1 and "none of 16 mesh files resolve" in errors[0]
    assert "package://fake_arm/meshes/" in errors[0]


# ----------------------------------------------------------------------------- tracking
@pytest.mark.parametrize("space", ["task", "joint"])
@pytest.mark.parametrize("arm", ["ur3", "ur5", "ur10", "panda", "xarm7", "z1", "so101"])
def test_default_runs_track_after_the_transient(arm, space):
    # `track.py --robot ARM --space SPACE` as it runs by default (30 s, a perfect model, RK4 at
    # dt = 10 ms, the URDF's torque limits): computed torque / operational space with the arm's
    # Kp = 100 s⁻², Kd = 20 s⁻¹ (time constant 0.1 s) start on the reference, so after 2 s (20
    # time constants) only the zero-order-hold error is left: the torque of t_k held for 10 ms
    # while M(q) and n(q, v) move, ~ (dt/2)·|ṅ|/(M·Kp): about 1e-3 rad in joint space and
    # 1e-5..1e-4 m in task space, where the circle is slow (0.2 rad/s). Measured over the whole
    # run after 2 s: joint 2.1e-4..1.1e-3 rad, task 9e-6..1.2e-4 m RMS (xArm7 the largest, its
    # error growing to 2.1e-4 m RMS in the last 8 s): the README quotes these bounds.
    from stack.scenario import Scenario, run

    log, setup = run(Scenario(robot=arm, space=space))
    assert log.t[-1] == 30.0  # the default run, whole
    assert not log.diverged and log.metrics()["saturated_time"] == 0.0
    if space == "task":
        assert setup.task.kind == "position" and setup.controller.name == "operational-space"
        e = np.linalg.norm(log.task_errors(), axis=1)
        bound = 2.5e-4  # [m]
    else:
        assert setup.controller.name == "computed-torque"
        e = np.linalg.norm(log.q_ref - log.q, axis=1)
        bound = 2e-3  # [rad]
    for window in (log.t >= 2.0, log.t >= 22.0):  # after the transient, and its last 8 s
        assert np.sqrt(np.mean(e[window] ** 2)) < bound
    if setup.robot.nv > 3 and space == "task":  # redundant for a 3-D position task
        assert setup.controller.posture is not None


def test_user_locks_add_to_the_catalogues():
    # panda's fingers stay locked; locking joint 7 as well leaves 6 joints, held at home
    robot = stack.load_robot("panda", locked_joints=["panda_joint7"])
    assert robot.nv == 6 and "panda_joint7" not in robot.joint_names
    full = stack.load_robot("panda")
    np.testing.assert_array_equal(robot.home, full.home[:6])
    # the locked joint sits at its home value π/4: the hand is where the full arm puts it
    np.testing.assert_allclose(robot.frame_position(robot.home),
                               full.frame_position(full.home), atol=1e-12)
