"""Analytic 2R IK and damped-least-squares IK."""

import numpy as np
import pytest
import report_model as ref

from stack.errors import InvalidArgument, NotConverged, Unreachable
from stack.kinematics import TwoLinkGeometry, ik_2r, ik_dls
from stack.task_space import TaskSpace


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
