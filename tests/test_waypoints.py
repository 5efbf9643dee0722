"""Joint waypoint paths: toppra's time-optimal timing against the limits (sampled densely),
its exact derivatives, computed torque tracking it, and the fixed timing in the same time."""

import json

import numpy as np
import pinocchio as pin
import pytest

import stack
from stack.cli.track import main
from stack.model.limits import JointLimits
from stack.scenario import Scenario, run
from stack.trajectories.waypoints import FixedTimeSpline, ToppraTrajectory


def waypoints(robot, n=8, seed=0):
    lim = JointLimits.of(robot)
    rng = np.random.default_rng(seed)
    w = robot.home + rng.uniform(-0.6, 0.6, (n, robot.nv))
    w[0] = w[-1] = robot.home
    return np.clip(w, lim.q_min + 0.05, lim.q_max - 0.05)


def peak_ratios(robot, trajectory, samples=20000):
    model, data = robot.model, robot.model.createData()
    t = np.linspace(0.0, trajectory.duration, samples)
    s = trajectory.sample_many(t)
    tau = np.array([pin.rnea(model, data, s.value[i], s.derivative[i], s.second_derivative[i])
                    for i in range(samples)])
    return (np.max(np.abs(s.derivative) / model.velocityLimit),
            np.max(np.abs(tau) / robot.torque_limit))


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_toppra_keeps_the_velocity_and_torque_limits_everywhere(arm):
    robot = stack.load_robot(arm)
    w = waypoints(robot)
    trajectory = ToppraTrajectory(robot.model, w, robot.model.velocityLimit, robot.torque_limit,
                                  torque_margin=0.1)
    velocity, torque = peak_ratios(robot, trajectory)  # 5× denser than its own check
    assert velocity <= 1.0 + 1e-6 and torque <= 1.0 + 1e-6  # the limits themselves
    # the 10 % held back for feedback, to the precision of the 4000-sample check (between its
    # samples the held-back limit is exceeded by up to 6e-4 of it, never the limit itself)
    assert torque <= 0.9 * (1 + 1e-3)
    assert velocity > 0.999 or torque > 0.899  # and it is time-optimal: some limit is reached
    assert trajectory.info["stretch"] < 1.02  # the dense check slowed it by under 2 %
    # the same path in the same time, evenly timed, breaks a limit
    fixed = FixedTimeSpline(w, trajectory.duration)
    assert max(peak_ratios(robot, fixed)) > 1.2
    # through every waypoint, from rest to rest
    start, end = trajectory.sample(0.0), trajectory.sample(trajectory.duration)
    assert np.allclose(start.value, w[0]) and np.allclose(end.value, w[-1])
    assert np.allclose(start.derivative, 0) and np.allclose(end.derivative, 0)


def test_the_derivatives_are_exact():
    robot = stack.load_robot("ur5")
    trajectory = ToppraTrajectory(robot.model, waypoints(robot), robot.model.velocityLimit,
                                  robot.torque_limit)
    t = np.linspace(0.05, trajectory.duration - 0.05, 200)
    h = 1e-6
    s, plus, minus = (trajectory.sample_many(t + d) for d in (0.0, h, -h))
    assert np.max(np.abs((plus.value - minus.value) / (2 * h) - s.derivative)) < 1e-6
    # the acceleration is piecewise constant along the path: compare away from its steps
    fd = (plus.derivative - minus.derivative) / (2 * h)
    agree = np.abs(fd - s.second_derivative) < 1e-4
    assert agree.mean() > 0.95


def test_computed_torque_tracks_the_toppra_path_unsaturated_where_fixed_timing_fails(tmp_path):
    robot = stack.load_robot("ur5")
    w = waypoints(robot).tolist()
    base = Scenario(robot="ur5", space="joint", trajectory="waypoints", dt=0.002,
                    params={"points": w}, duration=4.0)
    log, setup = run(base)
    info = setup.settings["trajectory_info"]
    assert log.metrics()["saturated_time"] == 0.0
    assert log.metrics()["limits"]["torque"]["time_beyond"] == 0.0
    fixed, _ = run(base.replace(params={"points": w, "timing": "fixed",
                                        "tf": info["duration"]}))
    limits = fixed.metrics()["limits"]
    assert limits["velocity"]["time_beyond"] > 0 or fixed.metrics()["saturated_time"] > 0
    # the fixed timing's record says so before the run: its reference breaks a limit
    ratios = fixed.settings["trajectory_info"]["peak_ratios"]
    assert max(ratios["velocity"], ratios["torque"]) > 1.0


def test_waypoints_on_the_command_line(tmp_path, capsys):
    robot = stack.load_robot("ur5")
    w = waypoints(robot, n=4)
    text = ";".join(",".join(f"{x:.6f}" for x in row) for row in w)
    csv = tmp_path / "w.csv"
    csv.write_text("\n".join(",".join(f"{x:.6f}" for x in row) for row in w) + "\n")
    run_ = ["--robot", "ur5", "--space", "joint", "--trajectory", "waypoints", "--duration",
            "3", "--no-plot", "--quiet"]
    assert main([*run_, "--waypoints", text, "--out", str(tmp_path / "a")]) == 0
    assert main([*run_, "--waypoints", str(csv), "--out", str(tmp_path / "b")]) == 0
    a, b = (json.loads((tmp_path / x / "summary.json").read_text()) for x in "ab")
    assert a["settings"]["trajectory_info"]["duration"] == b["settings"]["trajectory_info"][
        "duration"]
    assert a["settings"]["trajectory_info"]["status"].startswith("Ok")
    # --timing fixed --duration T: the path takes the run's T
    assert main([*run_, "--waypoints", text, "--timing", "fixed", "--out",
                 str(tmp_path / "f")]) == 0
    info = json.loads((tmp_path / "f" / "summary.json").read_text())["settings"]
    assert info["trajectory_info"]["duration"] == 3.0 and info["trajectory_params"]["tf"] == 3.0
    for extra, words in (
        ([], "needs --waypoints"),
        (["--waypoints", "0,0;1,1"], "give at least 2 waypoints of 6 joint values"),
        (["--waypoints", text.replace(text.split(",")[2], "9", 1)], "outside its limits"),
        (["--waypoints", f"{text};{text.split(';')[-1]}"], "are the same point"),
        (["--waypoints", text, "--torque-margin", "1.5"], "--torque-margin must be in [0, 1)"),
    ):
        assert main([*run_, *extra, "--out", str(tmp_path / "c")]) == 2, extra
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1, err


def test_task_space_waypoints_are_followed_through_ik_along_the_path(tmp_path, capsys):
    run_ = ["--space", "task", "--trajectory", "waypoints", "--duration", "4", "--no-plot",
            "--quiet"]
    points = "0.5,0.1,0.3;0.45,0.2,0.35;0.55,0.0,0.4;0.5,0.1,0.3"
    assert main(["--robot", "ur5", *run_, "--waypoints", points, "--out",
                 str(tmp_path / "a")]) == 0
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["metrics"]["task"]["final"] < 1e-5  # on the last waypoint [m]
    assert summary["metrics"]["task"]["max"] < 0.02  # started on the path, followed it
    targets = np.array([[float(x) for x in row.split(",")] for row in points.split(";")])
    _, setup = run(Scenario(robot="ur5", space="task", trajectory="waypoints", duration=1.0,
                            params={"points": targets.tolist(), "space": "task"}))
    joint = setup.trajectory.waypoints  # the IK of each, which the joint path goes through
    for q, target in zip(joint, targets):
        assert np.max(np.abs(setup.task.x(q) - target)) < 1e-9
    for robot, pts, words in (
        ("ur5", "0.5,0.1,0.3;3,0.2,0.35", "task waypoint 2 [3.0, 0.2, 0.35] m: IK from "
                                         "waypoint 1 does not reach it"),
        ("two_link", "0.4,0.5;0.9,0.0", "task waypoint 2 [0.9, 0.0] m"),  # at full reach
        ("two_link", "0.4,0.5;0.1", "waypoints have rows of [2, 1] values: give at least 2 "
                                    "waypoints of 2 task coordinates [m] each"),
    ):
        assert main(["--robot", robot, *run_, "--waypoints", pts, "--out",
                     str(tmp_path / "b")]) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1, err


def test_toppra_with_acceleration_limits_keeps_them_too():
    robot = stack.load_robot("panda")
    trajectory = ToppraTrajectory(robot.model, waypoints(robot, n=5), robot.model.velocityLimit,
                                  robot.torque_limit, a_max=2.0)
    t = np.linspace(0.0, trajectory.duration, 20000)
    a = trajectory.sample_many(t).second_derivative
    assert np.max(np.abs(a)) <= 2.0 * (1 + 1e-6)
    assert trajectory.info["peak_ratios"]["acceleration"] > 0.99  # the binding limit
