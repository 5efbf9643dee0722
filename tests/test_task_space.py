"""Task position, Jacobian, drift and task-space inertia against closed forms and finite
differences."""

import numpy as np
import pinocchio as pin
import pytest
import report_model as ref
from conftest import planar_chain_urdf

import stack
from stack.model.joint_axes import planar_axis
from stack.task_space import TaskSpace, damped_inverse_spd


def test_planar_task_is_report_xy(two_link_task, rng):
    np.testing.assert_array_equal(two_link_task.S, [[1, 0, 0], [0, 0, 1]])
    for q in rng.uniform(-np.pi, np.pi, (100, 2)):
        np.testing.assert_allclose(two_link_task.x(q), ref.fk(q), atol=1e-14)
        np.testing.assert_allclose(two_link_task.jacobian(q), ref.jacobian(q), atol=1e-14)


def _fd_jacobian(task, q, h=1e-6):
    model = task.robot.model
    cols = []
    for i in range(model.nv):
        dq = np.zeros(model.nv)
        dq[i] = h
        cols.append(
            (task.x(pin.integrate(model, q, dq)) - task.x(pin.integrate(model, q, -dq))) / (2 * h)
        )
    return np.array(cols).T


@pytest.mark.parametrize("robot_name", ["two_link", "three_link"])
def test_jacobian_and_drift_against_finite_differences(request, rng, robot_name):
    robot = request.getfixturevalue(robot_name)
    for kind in ("planar", "position"):
        task = TaskSpace(robot, kind)
        for _ in range(20):
            q = rng.uniform(-np.pi, np.pi, robot.nq)
            v = rng.uniform(-2, 2, robot.nv)
            np.testing.assert_allclose(task.jacobian(q), _fd_jacobian(task, q), atol=1e-8)
            # J̇·v = d/dt (J(q(t)) v) along q(t) = q + t v
            h = 1e-6
            dJ_fd = (task.jacobian(q + h * v) - task.jacobian(q - h * v)) @ v / (2 * h)
            np.testing.assert_allclose(task.dJ_v(q, v), dJ_fd, atol=1e-6)


def test_task_inertia_is_report_mass_mu(two_link_task, rng):
    checked = 0
    for q in rng.uniform(-np.pi, np.pi, (50, 2)):
        J = ref.jacobian(q)
        if abs(np.linalg.det(J)) < 0.05:
            continue
        Jinv = np.linalg.inv(J)
        np.testing.assert_allclose(
            two_link_task.inertia(q), Jinv.T @ ref.inertia(q) @ Jinv, rtol=1e-10
        )
        checked += 1
    assert checked >= 30


def test_task_bias_is_report_n_mu(two_link_task, rng):
    # the report: n_mu = J^-T (n - M J^-1 Jdot qdot)
    checked = 0
    for q, v in zip(rng.uniform(-np.pi, np.pi, (50, 2)), rng.uniform(-2, 2, (50, 2))):
        J = ref.jacobian(q)
        if abs(np.linalg.det(J)) < 0.05:
            continue
        n = ref.coriolis(q, v) + ref.gravity(q)
        dJ_v = two_link_task.dJ_v(q, v)
        expected = np.linalg.solve(J.T, n - ref.inertia(q) @ np.linalg.solve(J, dJ_v))
        np.testing.assert_allclose(two_link_task.bias(q, v), expected, rtol=1e-9, atol=1e-9)
        checked += 1
    assert checked >= 30


def test_task_inertia_stays_bounded_at_singularity(two_link_task):
    for q2 in (0.0, 1e-9, 1e-5, np.pi):
        Lambda = two_link_task.inertia([0.4, q2])
        assert np.all(np.isfinite(Lambda))
        assert np.linalg.norm(Lambda) < 1e5  # bounded by 1/(rcond · w_max)


def test_damped_inverse_exact_when_well_conditioned(rng):
    A = rng.normal(size=(3, 3))
    A = A @ A.T + np.eye(3)
    np.testing.assert_allclose(damped_inverse_spd(A), np.linalg.inv(A), rtol=1e-12)
    singular = np.diag([1.0, 0.0])
    inv = damped_inverse_spd(singular)
    np.testing.assert_allclose(inv, np.diag([1.0, 1e3]))


# ----------------------------------------------------------------------------- planar arms
def test_planar_axis_of_the_two_link_arm_and_none_for_ur5(two_link, ur5_pose):
    for options in ({}, {"min_revolute": 2, "revolute_only": True}):
        np.testing.assert_allclose(planar_axis(two_link.model, **options), [0, -1, 0], atol=1e-15)
    assert planar_axis(ur5_pose.robot.model) is None  # its joint axes are not parallel
    one_joint = pin.buildModelFromXML(planar_chain_urdf([0.5], [1.0]))
    assert planar_axis(one_joint) is not None and planar_axis(one_joint, min_revolute=2) is None


def test_planar_axis_with_a_prismatic_joint(tmp_path):
    # revolute, prismatic (along the revolute axes), revolute: the prismatic joint is ignored
    # unless revolute_only, so the task plane exists but the default task kind is 'position'
    xml = planar_chain_urdf([0.5, 0.4, 0.3], [1.0, 1.0, 1.0]).replace(
        '<joint name="joint2" type="revolute">', '<joint name="joint2" type="prismatic">'
    )
    model = pin.buildModelFromXML(xml)
    np.testing.assert_allclose(planar_axis(model), [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(planar_axis(model, min_revolute=2), [0, -1, 0], atol=1e-15)
    assert planar_axis(model, min_revolute=3) is None
    assert planar_axis(model, revolute_only=True) is None
    (tmp_path / "slider.urdf").write_text(xml)
    robot = stack.load_robot(tmp_path / "slider.urdf")
    assert robot.task_kind == "position"
    np.testing.assert_array_equal(TaskSpace(robot, "planar").S, [[1, 0, 0], [0, 0, 1]])


def test_unknown_task_kind(two_link):
    from stack.errors import InvalidArgument

    with pytest.raises(InvalidArgument, match="valid kinds: planar, position"):
        TaskSpace(two_link, "orientation")


# ----------------------------------------------------------------------------- 6-D pose
@pytest.fixture(scope="module")
def ur5_pose():
    import stack

    return TaskSpace(stack.load_robot("ur5"), "pose")


def test_pose_jacobian_against_finite_differences(ur5_pose, rng):
    # linear rows: d p / dq; angular rows: ω with exp(ω h) = R(q + h e_i) R(q)ᵀ
    task, model = ur5_pose, ur5_pose.robot.model
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, model.nq)
        J = task.jacobian(q)
        h = 1e-6
        for i in range(model.nv):
            dq = np.zeros(model.nv)
            dq[i] = h
            plus, minus = task.x(q + dq), task.x(q - dq)
            np.testing.assert_allclose(J[:3, i], (plus[:3] - minus[:3]) / (2 * h), atol=1e-7)
            omega = pin.log3(pin.exp3(plus[3:]) @ pin.exp3(minus[3:]).T) / (2 * h)
            np.testing.assert_allclose(J[3:, i], omega, atol=1e-7)


def test_pose_drift_against_finite_differences(ur5_pose, rng):
    task = ur5_pose
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 6)
        v = rng.uniform(-2, 2, 6)
        h = 1e-6
        dJ_fd = (task.jacobian(q + h * v) - task.jacobian(q - h * v)) @ v / (2 * h)
        np.testing.assert_allclose(task.dJ_v(q, v), dJ_fd, atol=1e-6)


def test_pose_error_is_measured_on_so3(ur5_pose):
    x = ur5_pose.x(ur5_pose.robot.home)
    np.testing.assert_allclose(ur5_pose.error(x, x), np.zeros(6), atol=1e-14)
    axis = np.array([0.0, 0.6, 0.8])
    R_d = pin.exp3(0.3 * axis) @ pin.exp3(x[3:])  # the reference turned 0.3 rad about axis
    x_d = np.concatenate((x[:3] + [0.01, 0, 0], pin.log3(R_d)))
    np.testing.assert_allclose(ur5_pose.error(x_d, x), [0.01, 0, 0, *(0.3 * axis)], atol=1e-12)
    # near a half turn the rotation vectors jump, the error does not
    R_a = pin.exp3(np.array([0, 0, np.pi - 1e-3]))
    R_b = pin.exp3(np.array([0, 0, -(np.pi - 1e-3)]))
    x_a = np.concatenate((np.zeros(3), pin.log3(R_a)))
    x_b = np.concatenate((np.zeros(3), pin.log3(R_b)))
    # R_a R_bᵀ = Rz(π − ε − (π + ε)) = Rz(−2ε)
    np.testing.assert_allclose(ur5_pose.error(x_a, x_b), [0, 0, 0, 0, 0, -2e-3], atol=1e-9)
