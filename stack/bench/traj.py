"""Benchmarks of the timed references (``scripts/bench.py``): toppra's parameterisation of a
10-waypoint UR5 path under velocity and torque limits, and one ruckig retarget on Panda."""

from __future__ import annotations

import time

import numpy as np

from stack.bench.timing import best_times
from stack.model.limits import JointLimits
from stack.model.robot import load_robot

TOPPRA_TARGET_S = 0.5  # the issue's target for 10 UR5 waypoints with torque constraints
RETARGET_TARGET_US = 20.0  # one retarget on a 7-DOF arm


def _waypoints(robot, n, seed=0):
    lim = JointLimits.of(robot)
    rng = np.random.default_rng(seed)
    w = robot.home + rng.uniform(-0.6, 0.6, (n, robot.nv))
    w[0] = robot.home
    return np.clip(w, lim.q_min + 0.05, lim.q_max - 0.05)


def toppra_time(repeats=3) -> dict:
    """Seconds to time a 10-waypoint UR5 path with toppra, dense check included (best of
    ``repeats``, after one warm-up that pays toppra's imports)."""
    from stack.trajectories.waypoints import ToppraTrajectory

    robot = load_robot("ur5")
    w = _waypoints(robot, 10)
    args = (robot.model, w, robot.model.velocityLimit, robot.torque_limit)
    ToppraTrajectory(*args)
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        trajectory = ToppraTrajectory(*args)
        best = min(best, time.perf_counter() - start)
    return {"waypoints": 10, "seconds": best, "duration": trajectory.duration,
            "target_s": TOPPRA_TARGET_S}


def retarget_time(number=2000) -> dict:
    """µs per ruckig retarget on Panda (state sampled, one segment planned), best of 5."""
    from stack.trajectories.online import RuckigTrajectory

    robot = load_robot("panda")
    lim = JointLimits.of(robot)
    w = _waypoints(robot, 3)
    trajectory = RuckigTrajectory(w[0], w[1:], lim.v_max, 10.0, 100.0)
    t = 0.3 * trajectory.duration
    target = w[-1]
    us = best_times([lambda: trajectory.retarget(t, target)], number)[0]
    return {"dof": robot.nv, "us": us, "target_us": RETARGET_TARGET_US}


def format_traj(toppra: dict, retarget: dict) -> list[str]:
    lines = ["", "timed references"]
    if toppra:
        lines.append(f"toppra, UR5, {toppra['waypoints']} waypoints, velocity + torque limits: "
                     f"{toppra['seconds']:.3f} s (target ≤ {toppra['target_s']:g} s), "
                     f"trajectory {toppra['duration']:.3f} s")
    if retarget:
        lines.append(f"ruckig retarget, {retarget['dof']}-DOF: {retarget['us']:.1f} µs "
                     f"(target ≤ {retarget['target_us']:g} µs)")
    return lines
