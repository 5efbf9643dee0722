"""The Pinocchio model of the report's arm against the report's closed forms."""

import numpy as np
import pytest
import report_model as ref

import stack
from stack.errors import FrameNotFound, InvalidArgument, RobotLoadError, UnknownRobot

N_STATES = 100


def random_states(rng, n=N_STATES):
    return (
        rng.uniform(-np.pi, np.pi, (n, 2)),
        rng.uniform(-3, 3, (n, 2)),
        rng.uniform(-10, 10, (n, 2)),
    )


@pytest.mark.parametrize("gravity", [True, False])
def test_dynamics_equal_report_closed_forms(rng, gravity):
    robot = stack.load_robot("two_link", gravity=gravity)
    g = ref.G if gravity else 0.0
    for q, v, _ in zip(*random_states(rng)):
        M = robot.mass_matrix(q)
        np.testing.assert_allclose(M, ref.inertia(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(robot.gravity(q), ref.gravity(q, g=g), rtol=0, atol=1e-12)
        n = ref.coriolis(q, v) + ref.gravity(q, g=g)
        np.testing.assert_allclose(robot.nonlinear_effects(q, v), n, rtol=0, atol=1e-12)


def test_gravity_is_not_zero_in_a_vertical_plane(two_link):
    # θ = 0 (horizontal, both links along +x): the largest gravity torque, (a1 m1 + a1 m2 + a2 m2) g
    np.testing.assert_allclose(two_link.gravity([0, 0]), [1.9 * 9.81, 0.4 * 9.81], atol=1e-12)


def test_rnea_is_M_a_plus_n_and_aba_inverts_it(two_link, rng):
    for q, v, a in zip(*random_states(rng)):
        M = two_link.mass_matrix(q)
        n = two_link.nonlinear_effects(q, v)
        tau = two_link.inverse_dynamics(q, v, a)
        np.testing.assert_allclose(tau, M @ a + n, rtol=0, atol=1e-10)
        np.testing.assert_allclose(two_link.forward_dynamics(q, v, tau), a, rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            two_link.forward_dynamics(q, v, tau), np.linalg.solve(M, tau - n), atol=1e-9
        )


def test_mass_matrix_is_symmetric_positive_definite(two_link, rng):
    for q in rng.uniform(-np.pi, np.pi, (50, 2)):
        M = two_link.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


def test_tip_position_is_the_report_fk(two_link, rng):
    for q in rng.uniform(-np.pi, np.pi, (100, 2)):
        p = two_link.frame_position(q)
        X, Y = ref.fk(q)
        np.testing.assert_allclose([p[0], p[2]], [X, Y], atol=1e-14)
        assert abs(p[1]) < 1e-14  # the arm stays in the world x-z plane


def test_unit_arm_has_unit_links_and_loads_dynamically():
    robot = stack.load_robot("two_link_unit")
    np.testing.assert_allclose(robot.frame_position([0, 0]), [2, 0, 0], atol=1e-14)
    assert np.linalg.eigvalsh(robot.mass_matrix([0.3, 0.4])).min() > 0
    assert robot.findings == []


def test_shipped_arm_description(two_link):
    assert (two_link.nq, two_link.nv) == (2, 2)
    assert two_link.joint_names == ["joint1", "joint2"]
    assert two_link.ee_frame == "tip" and two_link.task_kind == "planar"
    assert np.all(two_link.effort_limit > 0) and np.all(two_link.velocity_limit > 0)
    assert two_link.findings == []
    assert len(two_link.visual_model.geometryObjects) == 6  # base, 2 links, 2 joints, tip
    assert "two_link" in repr(two_link)


def test_gravity_off_zeroes_g_but_not_M(two_link):
    off = two_link.with_gravity(False)
    np.testing.assert_array_equal(off.gravity([0.2, 0.3]), [0, 0])
    np.testing.assert_array_equal(off.mass_matrix([0.2, 0.3]), two_link.mass_matrix([0.2, 0.3]))
    assert two_link.gravity_enabled and not off.gravity_enabled


def test_copy_is_independent(two_link):
    other = two_link.copy()
    other.model.inertias[2].mass = 5.0
    assert two_link.model.inertias[2].mass == 1.0


# ----------------------------------------------------------------------------- bad input
def test_unknown_robot_lists_choices():
    with pytest.raises(UnknownRobot, match="valid robots: .*two_link.*two_link_unit"):
        stack.load_robot("ur55")


def test_missing_urdf(tmp_path):
    with pytest.raises(RobotLoadError, match="does not exist"):
        stack.load_robot(tmp_path / "nope.urdf")


def test_malformed_urdf(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(RobotLoadError, match="not well-formed XML"):
        stack.load_robot(bad)
    wrong_root = tmp_path / "root.urdf"
    wrong_root.write_text("<sdf/>")
    with pytest.raises(RobotLoadError, match="expected <robot>"):
        stack.load_robot(wrong_root)


def test_unknown_frame_lists_frames():
    with pytest.raises(FrameNotFound, match="valid frames: .*tip"):
        stack.load_robot("two_link", ee_frame="hand")


@pytest.mark.parametrize(
    "call",
    [
        lambda r: r.mass_matrix([0.1, 0.2, 0.3]),
        lambda r: r.nonlinear_effects([0.1, 0.2], [0.1]),
        lambda r: r.inverse_dynamics([0.1, 0.2], [0, 0], [[1, 2]]),
        lambda r: r.forward_dynamics([0.1, 0.2], [0, 0], "ab"),
        lambda r: r.gravity([np.nan, 0]),
        lambda r: r.gravity(["1", "2"]),
        lambda r: r.gravity([True, False]),
    ],
)
def test_wrong_shapes_raise(two_link, call):
    with pytest.raises(InvalidArgument, match=r"shape|numbers|finite"):
        call(two_link)


def test_errors_share_one_root():
    for cls in (UnknownRobot, RobotLoadError, FrameNotFound, InvalidArgument):
        assert issubclass(cls, stack.StackError)
