"""Limits as constraints: the QP laws against their classic counterparts, their solutions
against the KKT conditions (independently of ProxQP), the viability bounds against a simulated
joint, and the limits presets end to end."""

import json

import numpy as np
import pinocchio as pin
import pytest

import stack
import stack.controllers.qp as qp
from stack.cli.track import main
from stack.controllers.registry import make_controller
from stack.limits import JointLimits, acceleration_bounds, exact_acceleration_bounds
from stack.presets import preset
from stack.reference import Reference
from stack.scenario import Scenario, run
from stack.task_space import TaskSpace

ARMS = ("two_link", "ur5", "panda")


@pytest.fixture(scope="module")
def arms():
    return {name: stack.load_robot(name) for name in ARMS}


def interior_states(robot, rng, n=5):
    """States well inside the limits, slow enough that no constraint binds."""
    lim = JointLimits.of(robot)
    lo = np.maximum(lim.q_min, -3.0)
    hi = np.minimum(lim.q_max, 3.0)
    for _ in range(n):
        q = robot.home + 0.3 * rng.uniform(-1, 1, robot.nv) * np.minimum(hi - lo, 1.0)
        q = np.clip(q, lo + 0.3 * (hi - lo), hi - 0.3 * (hi - lo))
        yield q, 0.05 * rng.standard_normal(robot.nv)


def task_reference(task, q, rng):
    x = task.x(q)
    return Reference(q, np.zeros(len(q)), np.zeros(len(q)), x + 0.005 * rng.standard_normal(task.m),
                     0.01 * rng.standard_normal(task.m), 0.01 * rng.standard_normal(task.m))


# ------------------------------------------------------------------ no constraint active
@pytest.mark.parametrize("arm", ARMS)
def test_qp_computed_torque_is_computed_torque_where_no_limit_binds(arms, arm):
    robot, rng = arms[arm], np.random.default_rng(0)
    ours = make_controller("qp-computed-torque", robot, kp=100, kd=20)
    classic = make_controller("computed-torque", robot, kp=100, kd=20, backend="python")
    for c in (ours, classic):
        c.reset(1e-3)
    for q, v in interior_states(robot, rng):
        ref = Reference(q + 0.01, v + 0.01, np.full(robot.nv, 0.1), None, None, None)
        tau, tau_ct = ours.step(0, q, v, ref), classic.step(0, q, v, ref)
        assert np.max(np.abs(tau - tau_ct)) <= 1e-8 * max(1.0, np.max(np.abs(tau_ct)))
    assert set(ours.diagnostics()["qp_status"]) == {0}


@pytest.mark.parametrize("arm, kind", [("two_link", None), ("ur5", "pose")])
def test_qp_inverse_dynamics_is_operational_space_on_a_non_redundant_task(arms, arm, kind):
    robot, rng = arms[arm], np.random.default_rng(1)
    task = TaskSpace(robot, kind)
    assert task.m == robot.nv
    ours = make_controller("qp-inverse-dynamics", robot, task, kp=100, kd=20)
    classic = make_controller("operational-space", robot, task, kp=100, kd=20, backend="python")
    for c in (ours, classic):
        c.reset(1e-3)
    for q, v in interior_states(robot, rng):
        ref = task_reference(task, q, rng)
        tau, tau_osc = ours.step(0, q, v, ref), classic.step(0, q, v, ref)
        assert np.max(np.abs(tau - tau_osc)) <= 1e-8 * max(1.0, np.max(np.abs(tau_osc)))
    assert set(ours.diagnostics()["qp_status"]) == {0}


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_on_a_redundant_arm_the_task_acceleration_is_the_operational_space_one(arms, arm):
    """Redundant (3-D position on 6 and 7 joints): the task's acceleration J a + J̇ v equals
    ẍ* exactly, as operational-space control's; the self-motion differs (the posture's
    Euclidean null-space projection here, the dynamically consistent one there)."""
    robot, rng = arms[arm], np.random.default_rng(2)
    task = TaskSpace(robot)
    assert task.m < robot.nv
    ours = make_controller("qp-inverse-dynamics", robot, task, kp=100, kd=20)
    ours.reset(1e-3)
    data = robot.model.createData()
    for q, v in interior_states(robot, rng):
        ref = task_reference(task, q, rng)
        tau = ours.step(0, q, v, ref)
        a = pin.aba(robot.model, data, q, v, tau)
        st = task.evaluate(robot.model, data, q, v)
        wanted = ref.ddx + 20 * (ref.dx - st.dx) + 100 * (ref.x - st.x)
        assert np.max(np.abs(st.J @ a + st.dJ_v - wanted)) <= 1e-8 * max(1.0, np.abs(wanted).max())


# ------------------------------------------------------------------ KKT, solver-independent
def check_kkt(problem: qp.Problem, tol_primal=1e-9, tol_dual=1e-7):
    """Primal feasibility and stationarity of a solved QP, from its data alone."""
    H, g, x = problem.H, problem.g, problem.x
    scale = max(1.0, np.abs(H).max() * np.abs(x).max(), np.abs(g).max())
    grad = H @ x + g
    n_rows = 0
    if problem.A is not None:
        assert np.max(np.abs(problem.A @ x - problem.b)) <= tol_primal * scale
        grad = grad + problem.A.T @ problem.y
    if problem.C is not None:
        Cx = problem.C @ x
        assert np.all(Cx >= problem.l - tol_primal * scale)
        assert np.all(Cx <= problem.u + tol_primal * scale)
        n_rows = problem.C.shape[0]
    assert np.all(x >= problem.lb - tol_primal * scale)
    assert np.all(x <= problem.ub + tol_primal * scale)
    z = problem.z
    if z is None:  # the cost's minimiser, all multipliers zero
        assert np.max(np.abs(grad)) <= tol_dual * scale
        return 0
    z_rows, z_box = z[:n_rows], z[n_rows:]
    if n_rows:
        grad = grad + problem.C.T @ z_rows
    grad = grad + z_box
    assert np.max(np.abs(grad)) <= tol_dual * scale, np.max(np.abs(grad))
    # complementarity: a positive multiplier at an upper bound, a negative one at a lower
    for values, lo, hi, mult in ((problem.C @ x if n_rows else np.zeros(0), problem.l,
                                  problem.u, z_rows), (x, problem.lb, problem.ub, z_box)):
        if mult.size == 0:
            continue
        big = np.abs(mult) > 1e-6 * scale
        at_hi = np.abs(values - hi) <= 1e-6 * scale
        at_lo = np.abs(values - lo) <= 1e-6 * scale
        assert np.all(~big | ((mult > 0) & at_hi) | ((mult < 0) & at_lo))
    return int(np.count_nonzero(np.abs(z) > 1e-6 * scale))


def test_constrained_solutions_meet_the_kkt_conditions(arms):
    rng = np.random.default_rng(3)
    active_seen = 0
    for arm in ARMS:
        robot = arms[arm]
        tight = JointLimits.of(robot, scale=0.05)  # torques bind on almost every state
        for name, kind in (("qp-computed-torque", None), ("qp-inverse-dynamics", None),
                           ("qp-resolved-rate", None)):
            task = TaskSpace(robot, kind)
            c = make_controller(name, robot, task, kp=400, kd=40, limits=tight) \
                if name != "qp-resolved-rate" else make_controller(name, robot, task, kp=400,
                                                                    limits=tight)
            c.reset(1e-2)
            for q, v in interior_states(robot, rng, n=4):
                ref = task_reference(task, q, rng)
                ref = Reference(q + 0.5, v + 1.0, np.full(robot.nv, 5.0), ref.x + 0.3, ref.dx,
                                ref.ddx)
                u = c.step(0, q, v * 20, ref)
                assert np.all(np.isfinite(u))
                if c.command == "torque":
                    assert np.all(np.abs(u) <= tight.tau_max)  # never beyond its limit
                if c.last is not None:
                    active_seen += check_kkt(c.last)
    assert active_seen > 20  # the constraints did bind


# ------------------------------------------------------------------ viability bounds
def test_the_shortcut_bounds_equal_the_exact_ones(arms):
    rng = np.random.default_rng(4)
    for robot in arms.values():
        for lim in (JointLimits.of(robot), JointLimits.of(robot, velocity="none")):
            for _ in range(3000):
                q = rng.uniform(lim.q_min - 0.01, lim.q_max + 0.01)
                v = rng.uniform(-3, 3, robot.nv) * rng.choice([0.01, 1.0])
                dt = rng.choice([1e-3, 1e-2])
                fast, exact = acceleration_bounds(q, v, dt, lim), exact_acceleration_bounds(
                    q, v, dt, lim)
                assert np.array_equal(fast[0], exact[0]) and np.array_equal(fast[1], exact[1])


def test_a_joint_kept_within_the_bounds_never_leaves_its_limits():
    """A double integrator (q⁺ = q + dt v + ½dt² a) driven by random accelerations within the
    bounds, from viable states: position and velocity stay inside their limits at every step
    (Del Prete's guarantee), where accelerations drawn unbounded cross them."""
    lim = JointLimits(np.array([-1.0]), np.array([1.0]), np.array([2.0]), np.array([np.inf]),
                      np.array([5.0]))
    rng = np.random.default_rng(5)
    dt = 0.01
    worst_q = worst_v = 0.0
    for trial in range(200):
        q, v = rng.uniform(-0.5, 0.5, 1), rng.uniform(-1, 1, 1)
        push = trial % 3  # 0: random inside the bounds; 1, 2: always at the upper, lower one
        for _ in range(300):
            lo, hi = acceleration_bounds(q, v, dt, lim)
            assert lo[0] <= hi[0] + 1e-9
            a = rng.uniform(lo, hi) if push == 0 else (hi if push == 1 else lo)
            q, v = q + dt * v + 0.5 * dt * dt * a, v + dt * a
            worst_q = max(worst_q, float(np.abs(q).max()))
            worst_v = max(worst_v, float(np.abs(v).max()))
    assert worst_q <= 1.0 + 1e-12 and worst_v <= 2.0 + 1e-12
    assert worst_q > 1.0 - 1e-6  # the limit was reached, not avoided


# ------------------------------------------------------------------ presets end to end
def _limits_of(summary):
    return summary["metrics"]["limits"]


@pytest.mark.parametrize("name, classic", [("limits-ur5-circle", "operational-space"),
                                           ("limits-panda-circle", "operational-space")])
def test_fast_circle_the_qp_keeps_every_limit_where_operational_space_saturates(
        tmp_path, name, classic):
    out = {}
    for law in ("qp-inverse-dynamics", classic):
        folder = tmp_path / law
        assert main(["--preset", name, "--controller", law, "--no-plot", "--quiet",
                     "--out", str(folder)]) == 0
        out[law] = json.loads((folder / "summary.json").read_text())
    ours, theirs = out["qp-inverse-dynamics"], out[classic]
    assert theirs["metrics"]["saturated_time"] > 0
    assert ours["metrics"]["saturated_time"] == 0.0  # nothing clipped, at any step
    for kind in ("position", "velocity", "torque"):
        assert _limits_of(ours)[kind] == {"time_beyond": 0.0, "max_excess": 0.0}, kind
    assert ours["metrics"]["task"]["rms"] <= theirs["metrics"]["task"]["rms"] * (1 + 1e-3)
    assert ours["metrics"]["task"]["final"] < 1e-4  # and it converges to the circle
    log = np.load(tmp_path / "qp-inverse-dynamics" / "log.npz")
    limit = np.array(ours["settings"]["torque_limit"])
    assert np.all(np.abs(log["tau_cmd"]) <= limit)
    assert len(log["qp_status"]) == ours["steps"]
    assert log["qp_solve_us"].shape == log["qp_status"].shape
    solver = ours["solver"]
    assert solver["status_counts"]["solved"] + solver["status_counts"]["solved, bounds relaxed"] > 0
    assert solver["steps"] == ours["steps"]


@pytest.mark.parametrize("integrator", ["rk4", "semi-implicit", "report"])
def test_the_qp_stops_a_joint_at_its_position_limit_where_computed_torque_crosses(integrator):
    base = preset("limits-panda-joint").replace(integrator=integrator)
    ours, _ = run(base)
    theirs, _ = run(base.replace(controller="computed-torque"))
    mine, classic = ours.metrics()["limits"], theirs.metrics()["limits"]
    assert mine["position"] == {"time_beyond": 0.0, "max_excess": 0.0}
    assert mine["velocity"] == {"time_beyond": 0.0, "max_excess": 0.0}
    assert classic["position"]["max_excess"] > 1.0  # 1.78 rad past the limit
    j = 3  # joint 4: it reaches its limits and stays on them
    lim = JointLimits.of(stack.load_robot("panda"))
    assert ours.q[:, j].max() > lim.q_max[j] - 0.01 and ours.q[:, j].min() < lim.q_min[j] + 0.01


# ------------------------------------------------------------------ faults and input
def test_a_failed_solve_stops_the_run_naming_the_step_and_the_reason(monkeypatch):
    monkeypatch.setattr(qp, "_solved", lambda status: False)
    log, _ = run(preset("limits-panda-joint").replace(duration=4.0))
    assert log.diverged
    assert "the QP of qp-computed-torque has no solution (ProxQP:" in log.divergence["cause"]
    assert 0 < log.divergence["time"] < 4.0
    assert np.all(np.isfinite(log.tau_cmd))  # every logged command a real one, never NaN


def test_limit_flags_and_a_start_outside_the_limits(tmp_path, capsys):
    run_ = ["--robot", "panda", "--space", "joint", "--duration", "0.1", "--no-plot", "--quiet"]
    assert main([*run_, "--velocity-limit", "fast", "--out", str(tmp_path / "a")]) == 2
    assert "--velocity-limit 'fast': give 'urdf'" in capsys.readouterr().err
    assert main([*run_, "--limit-scale", "0", "--out", str(tmp_path / "b")]) == 2
    assert "--limit-scale must be a positive number" in capsys.readouterr().err
    assert main([*run_, "--q0", "0,0,0,0,0,0,0", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "outside the joint position limits" in err
    assert "'panda_joint4' at 0, limits [-3.0718, -0.0698]" in err
    assert main([*run_, "--limit-scale", "0.5", "--velocity-limit", "1.5", "--out",
                 str(tmp_path / "d")]) == 0
    s = json.loads((tmp_path / "d" / "summary.json").read_text())["settings"]
    assert s["velocity_limit"] == [1.5] * 7 and s["limit_scale"] == 0.5
    assert s["torque_limit"] == [43.5] * 4 + [6.0] * 3


def test_scenario_limits_reach_the_law_and_the_metrics():
    log, setup = run(Scenario(robot="ur5", space="task", controller="qp-resolved-rate",
                              duration=0.5, velocity_limit=0.2))
    assert setup.controller.limits is setup.plant.limits
    assert np.all(setup.controller.limits.v_max == 0.2)
    assert log.metrics()["limits"]["velocity"]["time_beyond"] == 0.0
    assert np.max(np.abs(log.v)) <= 0.2
