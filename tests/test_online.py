"""Jerk-limited ruckig trajectories: the limits on dense samples, and q, v, a continuous across
retargets at random times."""

import numpy as np

import stack
from stack.model.limits import JointLimits
from stack.trajectories.online import RuckigTrajectory


def panda_trajectory(seed=0):
    robot = stack.load_robot("panda")
    lim = JointLimits.of(robot)
    rng = np.random.default_rng(seed)
    targets = robot.home + rng.uniform(-0.5, 0.5, (3, robot.nv))
    targets = np.clip(targets, lim.q_min + 0.1, lim.q_max - 0.1)
    return robot, RuckigTrajectory(robot.home, targets, lim.v_max, 10.0, 100.0), rng, lim


def check_limits(trajectory, samples=20000):
    t = np.linspace(0.0, trajectory.duration, samples)
    s = trajectory.sample_many(t)
    assert np.all(np.abs(s.derivative) <= trajectory.v_max * (1 + 1e-9) + 1e-12)
    assert np.all(np.abs(s.second_derivative) <= trajectory.a_max * (1 + 1e-9) + 1e-12)
    # the acceleration is continuous and piecewise linear: its slope is the jerk
    jerk = np.diff(s.second_derivative, axis=0) / np.diff(t)[:, None]
    assert np.all(np.abs(jerk) <= trajectory.j_max * (1 + 1e-6))
    return s


def test_the_limits_hold_on_dense_samples_and_the_targets_are_reached_at_rest():
    robot, trajectory, _, _ = panda_trajectory()
    check_limits(trajectory)
    end = trajectory.sample(trajectory.duration)
    assert np.allclose(end.derivative, 0) and np.allclose(end.second_derivative, 0)
    # the last segment ends on its target (the waypoints' last)
    last = trajectory.segments[-1][1]
    assert np.allclose(end.value, last.at_time(last.duration)[0])


def test_a_retarget_at_any_time_keeps_q_v_and_a_continuous():
    _, trajectory, rng, lim = panda_trajectory(seed=1)
    t = 0.0
    for _ in range(30):
        t += rng.uniform(0.01, 0.3)  # while moving, or at rest after the end
        before = trajectory.sample(t)
        target = np.clip(before.value + rng.uniform(-0.4, 0.4, trajectory.dim),
                         lim.q_min + 0.1, lim.q_max - 0.1)
        trajectory.retarget(t, target)
        after = trajectory.sample(t)
        for x, y in zip(before, after):
            assert np.max(np.abs(x - y)) < 1e-9
        # just after the replan, it moves on from there: no jump in q, v or a
        h = 1e-7
        near = trajectory.sample(t + h)
        assert np.max(np.abs(near.value - after.value)) < 1e-5
        assert np.max(np.abs(near.derivative - after.derivative)) < 1e-4
        assert np.max(np.abs(near.second_derivative - after.second_derivative)) < 1e-4
    check_limits(trajectory)
    end = trajectory.sample(trajectory.duration + 1.0)
    assert np.allclose(end.value, target) and np.allclose(end.derivative, 0)
