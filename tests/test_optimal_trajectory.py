"""--trajectory optimal: one optimal-control problem through the waypoints (crocoddyl, then
mim-solvers' CSQP). Its samples keep the limits, it uses less ∫τᵀτ dt than toppra's path in
the same time, it passes through the waypoints, its derivatives and torques are those of the
held controls, computed torque tracks it, and bad input is one line."""

import json

import numpy as np
import pinocchio as pin
import pytest

import stack
from stack.cli.track import main
from stack.model import optimal_control
from stack.model.limits import JointLimits
from stack.trajectories.optimal import WAYPOINT_TOL, OptimalTrajectory, Stretched, energy
from stack.trajectories.waypoints import ToppraTrajectory

# the docs' UR5 path (docs/trajectories.md): out and back through two waypoints
POINTS = "0,-1.2,1.6,-1.9,-1.57,0;0.6,-1,1.2,-1.5,-1.2,0.4;-0.4,-1.5,1.9,-2.2,-1.9,-0.4;" \
         "0,-1.2,1.6,-1.9,-1.57,0"
W = np.array([[float(x) for x in row.split(",")] for row in POINTS.split(";")])
SAMPLES = 20000


@pytest.fixture(scope="module")
def ur5():
    robot = stack.load_robot("ur5")
    return robot, JointLimits.of(robot)


@pytest.fixture(scope="module")
def optimal(ur5):
    robot, limits = ur5
    return OptimalTrajectory(robot.model, W, limits)  # time_weight 0: gravity sets T


def samples(trajectory, n=SAMPLES):
    t = np.linspace(0.0, trajectory.duration, n)
    return t, trajectory.sample_many(t)


def inverse_dynamics(model, s):
    data = model.createData()
    return np.array([pin.rnea(model, data, s.value[i], s.derivative[i], s.second_derivative[i])
                     for i in range(len(s.value))])


def test_the_samples_keep_every_limit(ur5, optimal):
    robot, limits = ur5
    _, s = samples(optimal)
    tau = inverse_dynamics(robot.model, s)
    # torques within the limits less the 10 % margin, between the knots too
    assert np.max(np.abs(tau) / limits.tau_max) <= 0.9 * (1 + 1e-6)
    velocity = np.max(np.abs(s.derivative) / limits.v_max)
    assert velocity <= 1.0  # (the knots hold 1 % back: between them it reaches 0.992)
    assert velocity > 0.98  # and the energy optimum does use the velocity it has
    assert np.all(s.value >= limits.q_min) and np.all(s.value <= limits.q_max)


def test_less_energy_than_toppra_in_the_same_time(ur5, optimal):
    robot, limits = ur5
    info = optimal.info
    t_min = optimal.toppra.duration
    # the duration was searched between toppra's time and 3× it: gravity makes it interior
    assert t_min < optimal.duration < 3.0 * t_min
    e = energy(robot.model, optimal, SAMPLES)
    same_time = energy(robot.model, Stretched(optimal.toppra, optimal.duration), SAMPLES)
    assert e == pytest.approx(info["energy"], rel=1e-3)
    assert e < 0.75 * same_time  # measured 0.68
    # and the held controls' own energy Σ ‖u_k‖² dt is what the samples' torques integrate to
    assert e == pytest.approx(optimal.solution.energy, rel=1e-3)
    # J(T) = E + λT with λ = 0: no duration tried did better (to the search's own solves)
    tried = [j for _, j in info["search"] if j is not None]
    assert len(tried) >= 8 and info["search"][0][0] >= t_min


def test_near_toppras_time_too(ur5):
    """At 1.1× toppra's time (tf fixed: at toppra's own time the 1 % tighter velocity bound
    leaves CSQP no feasible solution), against toppra's path stretched to it."""
    robot, limits = ur5
    toppra = ToppraTrajectory(robot.model, W, limits.v_max, limits.tau_max, torque_margin=0.1)
    tf = 1.1 * toppra.duration
    fixed = OptimalTrajectory(robot.model, W, limits, tf=tf)
    assert fixed.duration == tf and fixed.info["fixed_duration"]
    e, same_time = fixed.info["energy"], energy(robot.model, Stretched(toppra, tf), SAMPLES)
    assert e < 0.8 * same_time  # measured 0.69
    # even below toppra's energy at its own, shorter time
    assert e < energy(robot.model, toppra, SAMPLES)
    _, s = samples(fixed)
    assert np.max(np.abs(inverse_dynamics(robot.model, s)) / limits.tau_max) <= 0.9 * (1 + 1e-6)
    assert np.max(np.abs(s.derivative) / limits.v_max) <= 1.0


def test_through_the_waypoints_from_rest_to_rest(optimal):
    at = optimal.knots * optimal.dt  # each waypoint's knot time [s]
    s = optimal.sample_many(at)
    assert np.max(np.abs(s.value - W)) <= WAYPOINT_TOL
    assert optimal.info["waypoint_error"] < 1e-6  # measured ~1e-9
    assert np.max(np.abs(s.derivative[0])) == 0.0 and np.max(np.abs(s.derivative[-1])) < 1e-5
    after = optimal.sample(optimal.duration + 1.0)  # held on the last waypoint, at rest
    assert np.max(np.abs(after.value - W[-1])) <= WAYPOINT_TOL
    assert not after.derivative.any() and not after.second_derivative.any()


def test_the_derivatives_are_exact_and_the_torques_the_held_controls(ur5, optimal):
    robot, _ = ur5
    dt, h = optimal.dt, 1e-6
    # away from the knots, where the held controls (and so the accelerations) step
    t = np.concatenate([k * dt + np.linspace(0.05, 0.95, 9) * dt for k in range(optimal.problem.N)])
    s, plus, minus = (optimal.sample_many(t + d) for d in (0.0, h, -h))
    assert np.max(np.abs((plus.value - minus.value) / (2 * h) - s.derivative)) < 1e-6
    assert np.max(np.abs((plus.derivative - minus.derivative) / (2 * h)
                         - s.second_derivative)) < 1e-4
    # the inverse dynamics of the samples is the knot's control: τ = rnea(q, v, aba(q, v, u))
    tau = inverse_dynamics(robot.model, s)
    held = optimal.solution.us[(t // dt).astype(int)]
    assert np.max(np.abs(tau - held)) < 1e-3  # [N·m], of up to 135
    # q and v continuous across the knots, to the RK4 replay's error (measured ~3e-4 rad/s)
    knots = np.arange(1, optimal.problem.N) * dt
    left, right = optimal.sample_many(knots - 1e-9), optimal.sample_many(knots + 1e-9)
    assert np.max(np.abs(left.value - right.value)) < 1e-4
    assert np.max(np.abs(left.derivative - right.derivative)) < 1e-3
    assert optimal.info["knot_gap"] < 1e-3


def test_computed_torque_tracks_it_on_the_command_line(tmp_path, ur5, optimal):
    """A time weight shortens the motion: J = E + λT with λ = 1000 N²·m² ends below the
    λ = 0 duration, and computed torque follows it."""
    out = tmp_path / "run"
    code = main(["--robot", "ur5", "--space", "joint", "--trajectory", "optimal",
                 "--waypoints", POINTS, "--param", "time_weight=1000", "--controller",
                 "computed-torque", "--duration", "2", "--dt", "0.002", "--out", str(out),
                 "--no-plot", "--quiet"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    info = summary["settings"]["trajectory_info"]
    assert info["timing"] == "optimal" and info["time_weight"] == 1000.0
    assert info["duration"] < optimal.duration  # measured 1.30 s against 1.91 s
    assert info["energy"] > optimal.info["energy"]  # faster costs energy
    assert info["energy"] < 0.8 * info["toppra_energy_same_time"]
    assert summary["metrics"]["joint"]["rms"] < 3e-3  # [rad]
    assert summary["metrics"]["joint"]["final"] < 1e-4
    assert summary["metrics"]["saturated_time"] == 0.0


@pytest.mark.parametrize("extra, words", [
    (["--waypoints", "0,-1.2,1.6,-1.9,-1.57,0"], "give at least 2 waypoints of 6 joint values"),
    (["--waypoints", POINTS.replace("0.6,", "9,", 1)], "outside its limits"),
    (["--waypoints", POINTS, "--param", "tf=0.3"], "tf=0.3 s is shorter than 0.765 s"),
    (["--waypoints", POINTS, "--param", "speed=2"], "has no parameter speed; its parameters"),
    (["--waypoints", POINTS, "--param", "knots=2"], "knots must be a whole number in [3, 1000]"),
    (["--waypoints", POINTS, "--param", "time_weight=-1"], "time_weight must be ≥ 0"),
    ([], "trajectory 'optimal' needs --waypoints"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, extra, words):
    code = main(["--robot", "ur5", "--space", "joint", "--trajectory", "optimal", *extra,
                 "--duration", "1", "--no-plot", "--quiet", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and words in err and err.count("\n") == 1, err


def test_a_crocoddyl_that_crashes_is_one_line_not_a_crash(monkeypatch, tmp_path, capsys):
    """The install check (stack.model.optimal_control, shared with the mpc law) runs before
    crocoddyl is imported: a child that dies of SIGSEGV (crocoddyl on another Pinocchio) is
    one line naming the versions and exit 2."""
    monkeypatch.setattr(optimal_control, "PROBE",
                        "import os, signal; os.kill(os.getpid(), signal.SIGSEGV)")
    optimal_control.require_crocoddyl.cache_clear()
    try:
        code = main(["--robot", "ur5", "--space", "joint", "--trajectory", "optimal",
                     "--waypoints", "0,-1.2,1.6,-1.9,-1.57,0;0.6,-1,1.2,-1.5,-1.2,0.4",
                     "--duration", "1", "--no-plot", "--quiet", "--out", str(tmp_path / "x")])
    finally:
        optimal_control.require_crocoddyl.cache_clear()
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert "killed by signal 11" in err and "pin==4.0.*" in err
