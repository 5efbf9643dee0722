"""Task position, Jacobian, drift and task-space inertia against closed forms and finite
differences."""

import numpy as np
import pinocchio as pin
import pytest
import report_model as ref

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
    for q in rng.uniform(-np.pi, np.pi, (50, 2)):
        J = ref.jacobian(q)
        if abs(np.linalg.det(J)) < 0.05:
            continue
        Jinv = np.linalg.inv(J)
        np.testing.assert_allclose(
            two_link_task.inertia(q), Jinv.T @ ref.inertia(q) @ Jinv, rtol=1e-10
        )


def test_task_bias_is_report_n_mu(two_link_task, rng):
    # the report: n_mu = J^-T (n - M J^-1 Jdot qdot)
    for q, v in zip(rng.uniform(-np.pi, np.pi, (50, 2)), rng.uniform(-2, 2, (50, 2))):
        J = ref.jacobian(q)
        if abs(np.linalg.det(J)) < 0.05:
            continue
        n = ref.coriolis(q, v) + ref.gravity(q)
        dJ_v = two_link_task.dJ_v(q, v)
        expected = np.linalg.solve(J.T, n - ref.inertia(q) @ np.linalg.solve(J, dJ_v))
        np.testing.assert_allclose(two_link_task.bias(q, v), expected, rtol=1e-9, atol=1e-9)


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


def test_unknown_task_kind(two_link):
    from stack.errors import InvalidArgument

    with pytest.raises(InvalidArgument, match="valid kinds: planar, position"):
        TaskSpace(two_link, "orientation")
