"""Limits as constraints: the QP laws against their classic counterparts, their solutions
against the KKT conditions (independently of ProxQP), the viability bounds against a simulated
joint, and the limits presets end to end."""

import json

import numpy as np
import pinocchio as pin
import pytest

import stack
import stack.controllers.dense_qp as dense_qp
import stack.controllers.qp as qp
import stack.errors
from stack.cli.track import main
from stack.controllers import kernels
from stack.controllers.registry import make_controller
from stack.model.limits import JointLimits, acceleration_bounds, exact_acceleration_bounds
from stack.presets import preset
from stack.reference import Reference
from stack.scenario import Scenario, build, law_inputs, run, simulate_setup
from stack.task_space import TaskSpace

ARMS = ("two_link", "ur5", "panda")
# the compiled kernels where they are built (a C++ compiler at install), as in test_kernels.py
QP_KERNELS = bool(kernels.NAMES) and kernels.proxsuite_mismatch() is None
WHY_NO_QP_KERNELS = f"no QP kernels: {kernels.UNAVAILABLE or kernels.proxsuite_mismatch()}"
BACKENDS = ["python", pytest.param("compiled", marks=pytest.mark.skipif(
    not QP_KERNELS, reason=WHY_NO_QP_KERNELS))]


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
def test_on_a_redundant_arm_the_task_acceleration_is_short_by_the_posture_weight(arms, arm):
    """Redundant (3-D position on 6 and 7 joints), nothing binding: the posture is a term of
    weight ε = 1e-6 tr(JᵀJ), so the task's acceleration J a + J̇ v is ẍ* less exactly
    ε (J Jᵀ + ε I)⁻¹ (ẍ* − J̇ v − J a_posture), about 1e-6 of it; the self-motion is the
    posture's (its Euclidean null-space projection, not operational space's dynamically
    consistent one)."""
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
        J = st.J
        eps = qp.POSTURE_WEIGHT * np.trace(J.T @ J)
        a_posture = 10.0 * pin.difference(robot.model, q, robot.home) - 2 * np.sqrt(10.0) * v
        rhs = wanted - st.dJ_v - J @ a_posture
        short = eps * np.linalg.solve(J @ J.T + eps * np.eye(task.m), rhs)
        got = J @ a + st.dJ_v
        assert np.max(np.abs(got - (wanted - short))) <= 1e-9 * max(1.0, np.abs(wanted).max())
        assert 0 < np.abs(short).max() <= 1e-4 * np.abs(rhs).max()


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
            # the Python body, which keeps the problem it solved (``last``)
            c = make_controller(name, robot, task, kp=400, kd=40, limits=tight,
                                backend="python") \
                if name != "qp-resolved-rate" else make_controller(name, robot, task, kp=400,
                                                                    limits=tight)
            c.reset(1e-2)
            twin = None
            if name != "qp-resolved-rate" and QP_KERNELS:
                twin = make_controller(name, robot, task, kp=400, kd=40, limits=tight,
                                       backend="compiled")
                twin.reset(1e-2)
            for q, v in interior_states(robot, rng, n=4):
                ref = task_reference(task, q, rng)
                ref = Reference(q + 0.5, v + 1.0, np.full(robot.nv, 5.0), ref.x + 0.3, ref.dx,
                                ref.ddx)
                u = c.step(0, q, v * 20, ref)
                assert np.all(np.isfinite(u))
                if twin is not None:  # the kernel on the same (far, fast, tight) state
                    u_fast = twin.step(0, q, v * 20, ref)
                    assert np.abs(u_fast - u).max() <= 1e-9 * max(1.0, np.abs(u).max())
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
    """Started on the circle: the operational-space law saturates on every lap (in the last
    half of the run too, so from the circle's speed, not a transient); the QP never exceeds a
    limit, its constraints bind on every lap, and it tracks better than the clipped law."""
    out, logs = {}, {}
    for law in ("qp-inverse-dynamics", classic):
        folder = tmp_path / law
        assert main(["--preset", name, "--controller", law, "--no-plot", "--quiet",
                     "--out", str(folder)]) == 0
        out[law] = json.loads((folder / "summary.json").read_text())
        logs[law] = np.load(folder / "log.npz")
    ours, theirs = out["qp-inverse-dynamics"], out[classic]
    limit = np.array(ours["settings"]["torque_limit"])
    late = logs[classic]["t"] >= 5.0
    assert theirs["metrics"]["saturated_time"] > 0
    assert np.count_nonzero(np.any(np.abs(logs[classic]["tau_cmd"][late]) > limit, axis=1)) > 100
    assert ours["metrics"]["saturated_time"] == 0.0  # nothing clipped, at any step
    for kind in ("position", "velocity", "torque"):
        assert _limits_of(ours)[kind] == {"time_beyond": 0.0, "max_excess": 0.0}, kind
    assert ours["metrics"]["task"]["rms"] <= theirs["metrics"]["task"]["rms"]
    log = logs["qp-inverse-dynamics"]
    assert np.all(np.abs(log["tau_cmd"]) <= limit)
    assert len(log["qp_status"]) == ours["steps"]
    assert log["qp_solve_us"].shape == log["qp_status"].shape
    assert np.count_nonzero(log["qp_status"][late] > 0) > 100  # the QP's limits bind late too
    solver = ours["solver"]
    assert solver["status_counts"]["solved"] > 0
    assert solver["steps"] == ours["steps"]


@pytest.mark.skipif(not QP_KERNELS, reason=WHY_NO_QP_KERNELS)
@pytest.mark.parametrize("name", ["limits-ur5-circle", "limits-panda-circle",
                                  "limits-panda-joint"])
def test_the_kernel_solves_the_same_qps_as_the_python_body(name):
    """The compiled kernel against the Python body on every state of a preset's run (2 s),
    constraints binding on many of them: the same torque to ProxQP's tolerance, and the same
    record (status, iterations, active constraints)."""
    scenario = preset(name).replace(duration=2.0, backend="python")
    states = law_inputs(scenario)
    slow = build(scenario).controller
    fast = build(scenario.replace(backend="compiled")).controller
    assert (slow.backend, fast.backend) == ("python", "compiled")
    worst = 0.0
    for c in (slow, fast):
        c.reset(scenario.dt)
    for t, q, v, ref in states:
        tau_slow, tau_fast = slow.step(t, q, v, ref), fast.step(t, q, v, ref)
        assert np.all(np.isfinite(tau_fast))
        worst = max(worst, np.abs(tau_fast - tau_slow).max() / np.abs(tau_slow).max())
    assert worst <= 1e-9
    d_slow, d_fast = slow.diagnostics(), fast.diagnostics()
    assert np.count_nonzero(d_slow["qp_status"]) > 0.2 * len(states)
    for key in ("qp_status", "qp_iterations", "qp_active"):
        np.testing.assert_array_equal(d_fast[key], d_slow[key], err_msg=key)


@pytest.mark.skipif(not QP_KERNELS, reason=WHY_NO_QP_KERNELS)
def test_the_kernel_takes_the_same_fallbacks_as_the_python_body(monkeypatch):
    """ProxQP allowed one iteration (every QP with acceleration bounds fails): on every state
    of the joint preset's run (4 s) the kernel falls back where the body does, to the same
    problem, and gives its torque to 1e-9 relative (measured 2e-16)."""
    monkeypatch.setattr(dense_qp, "MAX_ITER", 1)
    monkeypatch.setattr(dense_qp, "MAX_ITER_IN", 1)
    scenario = preset("limits-panda-joint").replace(duration=4.0, backend="python")
    states = law_inputs(scenario)
    slow = build(scenario).controller
    fast = build(scenario.replace(backend="compiled")).controller
    for c in (slow, fast):
        c.reset(scenario.dt)
    worst = 0.0
    for t, q, v, ref in states:
        tau_slow, tau_fast = slow.step(t, q, v, ref), fast.step(t, q, v, ref)
        worst = max(worst, np.abs(tau_fast - tau_slow).max() / np.abs(tau_slow).max())
    assert worst <= 1e-9
    d_slow, d_fast = slow.diagnostics(), fast.diagnostics()
    assert np.count_nonzero(d_slow["qp_status"] == 3) > 100
    assert np.count_nonzero(d_slow["qp_status"] == 4) > 0
    for key in ("qp_status", "qp_iterations", "qp_active"):
        np.testing.assert_array_equal(d_fast[key], d_slow[key], err_msg=key)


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
@pytest.mark.parametrize("backend", BACKENDS)
def test_a_solver_that_fails_every_solve_ends_no_run(monkeypatch, backend):
    """ProxQP allowed one iteration (the kernel copies the settings when it is built): the
    QP, its relaxed form and the torque-box problem fail or stop short on many steps; the run
    goes on to its end on the fallbacks, each counted in the record, with every command
    finite and within the torque limits."""
    monkeypatch.setattr(dense_qp, "MAX_ITER", 1)
    monkeypatch.setattr(dense_qp, "MAX_ITER_IN", 1)
    log, setup = run(preset("limits-panda-joint").replace(duration=4.0, backend=backend))
    assert setup.controller.backend == backend
    assert not log.diverged and len(log.t) == 2001
    counts = log.diagnostics_summary["status_counts"]
    assert counts["solved"] == counts["solved, bounds relaxed"] == 0  # not in one iteration
    assert counts["fallback: torque bounds alone"] > 100
    assert counts["fallback: minimiser clipped"] > 0
    assert sum(counts.values()) == len(log.t)
    limit = setup.plant.torque_limit
    assert np.all(np.isfinite(log.tau_cmd)) and np.all(np.abs(log.tau_cmd) <= limit)


def test_the_fallback_solves_the_torque_box_problem(arms):
    """Where ProxQP fails on the QP and on its relaxed form (made to, here), the fallback's
    solution is that of the torque rows alone: it meets their KKT conditions
    (solver-independent), its torque is within the limits and the record says so."""
    robot, rng = arms["panda"], np.random.default_rng(7)
    task = TaskSpace(robot)
    tight = JointLimits.of(robot, scale=0.05)
    c = make_controller("qp-inverse-dynamics", robot, task, kp=400, kd=40, limits=tight,
                        backend="python")
    c.reset(1e-2)
    failed = lambda *args, **kwargs: (None, "PROXQP_MAX_ITER_REACHED", dense_qp.MAX_ITER)  # noqa: E731
    c._qp.solve = c._relaxed.solve = failed
    for q, v in interior_states(robot, rng, n=6):
        ref = task_reference(task, q, rng)
        ref = Reference(q, v, np.zeros(robot.nv), ref.x + 0.3, ref.dx, ref.ddx)
        tau = c.step(0, q, v * 20, ref)
        assert np.all(np.abs(tau) <= tight.tau_max)
        assert c.diagnostics()["qp_status"][-1] == 3
        assert np.all(np.isinf(c.last.lb)) and np.all(np.isinf(c.last.ub))
        assert check_kkt(c.last) > 0  # torque rows active: the box bound the solution
    summary = c.diagnostics_summary()["status_counts"]
    assert summary["fallback: torque bounds alone"] == 6


def test_the_collision_row_qps_are_solved_exactly_by_the_active_set_method():
    # QPs of the collision rows' shape (7 variables, two-sided torque rows, one-sided collision
    # rows, a box; the cost's curvature 1e-6 along four directions, as a redundant arm's
    # posture), x = 0 feasible and the cost's minimiser not: the active-set method's solution
    # meets the KKT conditions, and its cost is never above ProxQP's on the same QP
    from stack.controllers.active_set import FAILED, INFEASIBLE, solve_with_rows

    rng = np.random.default_rng(29)
    for _ in range(40):
        J = rng.normal(size=(3, 7))
        H = J.T @ J + 1e-6 * np.eye(7)
        g = rng.normal(size=7)
        B = rng.normal(size=(7, 7))
        M = B @ B.T + np.eye(7)
        m = int(rng.integers(1, 6))
        C = np.vstack((M, rng.normal(size=(m, 7))))
        l = np.concatenate((-rng.uniform(1, 20, 7), -rng.uniform(0.1, 2, m)))
        u = np.concatenate((rng.uniform(1, 20, 7), np.full(m, np.inf)))
        lb, ub = -rng.uniform(5, 50, 7), rng.uniform(5, 50, 7)
        problem, status, iterations = solve_with_rows(H, g, C, l, u, lb, ub)
        assert qp.is_solved(status) and iterations >= 1
        assert check_kkt(problem) >= 1  # (the tolerances ProxQP is held to)
        cost = 0.5 * problem.x @ H @ problem.x + g @ problem.x
        prox, prox_status, _ = dense_qp.DenseQP(7, 0, 7 + m).solve(H, g, None, None, C, l, u,
                                                                    lb, ub)
        assert qp.is_solved(prox_status)
        prox_cost = 0.5 * prox.x @ H @ prox.x + g @ prox.x
        assert cost <= prox_cost + 1e-9 * max(1.0, abs(prox_cost))
    # x₀ ≥ 1 and x₀ ≤ 0: no feasible point, said as such (the torque laws then relax the rows)
    C = np.array([[1.0, 0.0], [1.0, 0.0]])
    box = np.full(2, -9.0), np.full(2, 9.0)
    assert solve_with_rows(np.eye(2), np.zeros(2), C, np.array([1.0, -np.inf]),
                           np.array([np.inf, 0.0]), *box) == (None, INFEASIBLE, 0)
    # a cost it cannot take (not positive definite, not finite): a failure, the fallbacks next
    for H in (np.diag([1.0, -1.0]), np.diag([1.0, np.nan])):
        assert solve_with_rows(H, np.zeros(2), C, np.full(2, -1.0), np.full(2, 1.0), *box) == (
            None, FAILED, 0)


def test_a_failed_solve_is_retried_cold_on_a_new_problem():
    # DenseQP: a failed solve (here a QP with no solution, x₀ ≥ 1 and x₀ ≤ 0) is retried once
    # on a new ProxQP problem, which is then warm for the next and solves it
    H, g = np.eye(2), np.array([0.3, -0.2])
    C = np.array([[1.0, 0.0], [1.0, 0.0]])
    lb, ub = np.full(2, -10.0), np.full(2, 10.0)
    infeasible = (np.array([1.0, -np.inf]), np.array([np.inf, 0.0]))
    feasible = (np.array([-1.0, -np.inf]), np.array([np.inf, 1.0]))
    solver = dense_qp.DenseQP(2, 0, 2)
    first = solver.qp
    _, status, _ = solver.solve(H, g, None, None, C, *infeasible, lb, ub)
    assert status != "PROXQP_SOLVED"
    assert first.results.info.iter_ext == dense_qp.MAX_ITER  # (the first try's outer ones)
    assert solver.qp is not first and solver.ready  # the retry's new problem, set up
    retry = solver.qp
    problem, status, _ = solver.solve(H, g, None, None, C, *feasible, lb, ub)
    assert status == "PROXQP_SOLVED" and solver.qp is retry  # warm on the retry's problem
    np.testing.assert_allclose(problem.x, [-0.3, 0.2], atol=1e-8)  # −H⁻¹g, inside


def test_friction_compensation_is_refused_with_a_qp_law(tmp_path, capsys):
    assert main(["--robot", "panda", "--space", "joint", "--controller", "qp-computed-torque",
                 "--friction", "0.5", "0.3", "--compensate-friction", "--duration", "0.1",
                 "--no-plot", "--quiet", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "outside its torque bounds" in err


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


@pytest.mark.parametrize("backend", BACKENDS)
def test_two_runs_of_one_setup_are_the_same(backend):
    """reset() starts ProxQP's problems afresh: a warm start, preconditioner and step sizes
    kept from the first run made the second differ (0.48 mrad on this preset)."""
    setup = build(preset("limits-panda-joint").replace(duration=2.0, backend=backend))
    first, second = simulate_setup(setup), simulate_setup(setup)
    np.testing.assert_array_equal(first.q, second.q)
    for key, value in first.diagnostics.items():
        if key != "qp_solve_us":
            np.testing.assert_array_equal(second.diagnostics[key], value, err_msg=key)


@pytest.mark.skipif(not QP_KERNELS, reason=WHY_NO_QP_KERNELS)
def test_the_qp_kernels_need_the_proxsuite_they_were_built_with(arms, monkeypatch):
    monkeypatch.setattr(kernels.EXTENSION, "PROXSUITE_VERSION", "0.0.1")
    robot = arms["panda"]
    c = make_controller("qp-computed-torque", robot)
    assert c.backend == "python"
    assert "compiled with ProxQP 0.0.1" in kernels.why_not(c, type(c))
    with pytest.raises(stack.errors.InvalidArgument, match="compiled with ProxQP 0.0.1"):
        make_controller("qp-computed-torque", robot, backend="compiled")
    assert make_controller("computed-torque", robot).backend == "compiled"  # the others stay


# ------------------------------------------------------------------ fast circles (issue 26)
PANDA_EFFORT = np.array([87.0] * 4 + [12.0] * 3)  # the URDF's effort limits [N·m]


def fast_circle(radius, omega, torque, **changes) -> Scenario:
    """The Panda limits circle at the URDF's velocity limits, the torques at ``torque`` × the
    URDF's efforts (rounded as ``--torque-limit`` gives them: 26.1, …, 3.6), dt 2 ms."""
    return preset("limits-panda-circle").replace(
        limit_scale=1.0, torque_limit=[round(torque * e, 6) for e in PANDA_EFFORT],
        params={"omega": float(omega), "radius": float(radius)}, **changes)


def velocity_report(log, names):
    """metrics.limits.velocity's per-joint report recomputed from the log's velocities."""
    excess = np.abs(log.v) - log.limits.v_max
    j = int(np.argmax(excess.max(axis=0)))
    beyond = np.flatnonzero(excess[:, j] > 0)
    return {"joint": names[j], "time": float(log.t[beyond[0]]),
            "max_excess": float(excess[:, j].max()), "time_beyond": len(beyond) * log.dt}


@pytest.mark.parametrize("backend, duration", [("python", 2.0), pytest.param(
    "compiled", 10.0, marks=pytest.mark.skipif(not QP_KERNELS, reason=WHY_NO_QP_KERNELS))])
def test_the_issue_circle_runs_to_its_end_and_reports_the_velocity_it_could_not_hold(
        backend, duration):
    """Issue 26: r = 7 cm at ω = 11 rad/s, torques 0.3× (dt 2 ms). The relaxed QP there was
    feasible, yet ProxQP's cold retry, starting from the failed warm solve's multipliers and
    proximal parameters, failed at t = 1.44 s (PRIMAL_INFEASIBLE) or 1.706 s
    (MAX_ITER_REACHED) and ended the run. Now every QP is solved by ProxQP (no fallback is
    taken) to the run's end (the Python body over 2 s, past both instants; the kernel over the
    whole 10 s); the torque never exceeds its limit; the velocity the torques could not hold
    is reported once, as the log shows it."""
    log, setup = run(fast_circle(0.07, 11, 0.3, duration=duration, backend=backend))
    assert setup.controller.backend == backend
    assert not log.diverged and log.t[-1] == duration
    counts = log.diagnostics_summary["status_counts"]
    assert counts["fallback: torque bounds alone"] == counts["fallback: minimiser clipped"] == 0
    assert counts["solved, bounds relaxed"] > 50  # the torques cannot keep every bound
    assert np.all(np.abs(log.tau_cmd) <= setup.plant.torque_limit)
    velocity = log.metrics()["limits"]["velocity"]
    assert velocity["max_excess"] > 0.1  # [rad/s]: left, by more than the plant's error
    names = setup.robot.joint_names
    expected = velocity_report(log, names)
    worst = velocity["worst"]
    assert worst["joint"] == expected["joint"] and worst["time"] == expected["time"]
    assert worst["max_excess"] == pytest.approx(expected["max_excess"], rel=1e-12)
    assert worst["time_beyond"] == pytest.approx(expected["time_beyond"], rel=1e-12)
    assert worst["max_excess"] == velocity["max_excess"]
    assert worst["joint"] in velocity["joints"] and set(velocity["joints"]) <= set(names)


SWEEP = [(0.03, 16, 0.3), (0.05, 12, 0.4), (0.07, 11, 0.3), (0.08, 14, 0.35), (0.10, 8, 0.5),
         (0.10, 16, 0.3)]


@pytest.mark.parametrize("radius, omega, torque", SWEEP)
def test_fast_circles_run_to_their_end_with_no_solver_failure(radius, omega, torque):
    """A sweep of fast circles (r 3–10 cm, ω 8–16 rad/s, torques 0.3–0.5×), 3 s each (the
    fastest's reference leaves the joint limits later), on the default backend: no run ends
    early and ProxQP solves every QP it is given (no fallback)."""
    log, setup = run(fast_circle(radius, omega, torque, duration=3.0))
    assert not log.diverged and log.t[-1] == 3.0
    counts = log.diagnostics_summary["status_counts"]
    assert counts["fallback: torque bounds alone"] == counts["fallback: minimiser clipped"] == 0
    assert np.all(np.abs(log.tau_cmd) <= setup.plant.torque_limit)


def test_the_limit_report_names_the_joint_that_went_farthest_and_when():
    """ExcessMeter on a made-up run (dt 0.01 s, three joints, v_max 1): joint 1 beyond by 0.1
    at row 5, joint 2 by up to 0.5 over rows 10–19; whole or in blocks, the same report."""
    from stack.model.limits import ExcessMeter, limit_excess

    lim = JointLimits(np.full(3, -np.inf), np.full(3, np.inf), np.ones(3), np.full(3, np.inf),
                      np.full(3, 10.0))
    v = np.zeros((40, 3))
    v[5, 0] = -1.1
    v[10:20, 1] = 1.0 + np.linspace(0.05, 0.5, 10)
    names = ["a", "b", "c"]
    whole = limit_excess(lim, 0.01, np.zeros((40, 3)), v, None, names)["velocity"]
    assert whole["worst"] == {"joint": "b", "time": pytest.approx(0.10),
                              "max_excess": pytest.approx(0.5), "time_beyond": pytest.approx(0.10)}
    assert whole["joints"] == ["a", "b"]
    assert whole["time_beyond"] == pytest.approx(0.11)
    meter = ExcessMeter(lim, 0.01, names)
    for rows in (slice(0, 7), slice(7, 15), slice(15, 40)):
        meter.add(np.zeros((rows.stop - rows.start, 3)), v[rows], None)
    assert meter.result()["velocity"] == whole
    quiet = limit_excess(lim, 0.01, np.zeros((40, 3)), 0.5 * v / 2, None, names)["velocity"]
    assert quiet == {"time_beyond": 0.0, "max_excess": 0.0}  # nothing left: nothing named


@pytest.mark.skipif(not QP_KERNELS, reason=WHY_NO_QP_KERNELS)
def test_the_summary_says_once_which_joint_left_its_velocity_limit(tmp_path, capsys):
    """The command line: summary.json's metrics.limits.velocity.worst and one printed line
    with the same joint, time, excess and duration; a thinned log (--log-every) reports the
    same."""
    run_ = ["--preset", "limits-panda-circle", "--limit-scale", "1", "--param", "radius=0.07",
            "--param", "omega=11", "--torque-limit", "26.1,26.1,26.1,26.1,3.6,3.6,3.6",
            "--duration", "2", "--no-plot"]
    assert main([*run_, "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    worst = json.loads((tmp_path / "a" / "summary.json").read_text())["metrics"]["limits"][
        "velocity"]["worst"]
    lines = [line for line in out.splitlines() if "velocity limit left" in line]
    assert len(lines) == 1
    assert lines[0].startswith(
        f"velocity limit left: {worst['joint']} from t = {worst['time']:.6g} s, by up to "
        f"{worst['max_excess']:.3g} rad/s over {worst['time_beyond']:.3g} s")
    assert main([*run_, "--quiet", "--log-every", "7", "--out", str(tmp_path / "b")]) == 0
    thinned = json.loads((tmp_path / "b" / "summary.json").read_text())["metrics"]["limits"]
    assert thinned["velocity"]["worst"] == worst
