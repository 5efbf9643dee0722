"""The mpc law (crocoddyl, mim-solvers): the install check, its solves against the solver
called directly, its bounds and constraints, warm starts, the report's E6 and a mismatched
plant, its record in the run's files, and its bad options."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import stack
from stack.controllers.mpc.law import CSQP_TOLERANCE, FIRST_ITERS
from stack.controllers.mpc.problem import RELAX
from stack.controllers.registry import make_controller
from stack.errors import DependencyError
from stack.model import optimal_control as check
from stack.model.limits import JointLimits
from stack.presets import preset
from stack.reference import Reference
from stack.scenario import Scenario, build, run, simulate_setup

ROOT = Path(__file__).resolve().parents[1]


def test_check_runs_a_solve_and_names_versions():
    line = check.require_crocoddyl()
    found = check.versions()
    assert f"crocoddyl {found['crocoddyl']}" in line and f"pin {found['pin']}" in line
    assert found["pin"].startswith(check.BUILT_WITH)  # what pyproject holds it to


def test_check_turns_a_crash_into_one_line(monkeypatch):
    """A child that dies of a signal (as crocoddyl on another Pinocchio): one line naming the
    versions and the Pinocchio to install, not a crash of this process."""
    monkeypatch.setattr(check, "PROBE", "import os, signal; os.kill(os.getpid(), signal.SIGSEGV)")
    check.require_crocoddyl.cache_clear()
    try:
        with pytest.raises(DependencyError) as info:
            check.require_crocoddyl()
    finally:
        check.require_crocoddyl.cache_clear()
    message = str(info.value)
    assert "signal 11" in message and "\n" not in message
    assert f"pin {check.versions()['pin']}" in message and "pin==4.0.*" in message


def _state(setup):
    return np.concatenate([setup.q0, setup.v0])


@pytest.fixture(scope="module")
def ur5_reach():
    """The UR5 reach at 0.3× torque, made 0.3 s fast, 0.1 s of it, horizon 10: a run whose
    torques bind."""
    scenario = preset("mpc-ur5-reach")
    scenario = scenario.replace(duration=0.1, horizon=10,
                                params=dict(scenario.params, tf=0.3))
    setup = build(scenario)
    return setup, simulate_setup(setup)


def test_every_solve_keeps_the_torque_bounds(ur5_reach):
    setup, log = ur5_reach
    d = log.diagnostics
    tau_max = setup.plant.limits.tau_max
    assert d["mpc_solved"].all() and log.divergence is None
    assert np.nanmax(d["mpc_violation"]) <= 1e-9  # every solve's plan: |u| − τ_max over all knots
    assert np.all(np.abs(log.tau_cmd) <= tau_max + 1e-9)
    assert np.any(np.abs(log.tau_cmd) >= tau_max - 1e-9)  # the bounds bind (a real test)


def test_a_solve_is_crocoddyls_solution_of_the_same_problem():
    """The law's first solve (cold, FIRST_ITERS) against crocoddyl's Box-FDDP on the law's own
    problem from the same cold start: the same xs and us to 1e-8."""
    import crocoddyl

    setup = build(preset("mpc-ur5-reach").replace(duration=0.1, horizon=10))
    law = setup.controller
    law.reset(setup.scenario.dt)
    x0 = _state(setup)
    law.compute(0.0, setup.q0, setup.v0, setup.reference.at(0))
    solver = crocoddyl.SolverBoxFDDP(law.mpc.problem)
    xs, us = law.mpc.cold_start(x0)
    solver.solve(xs, us, FIRST_ITERS, False)
    _, plan_xs, plan_us = law.plan()
    assert np.max(np.abs(np.array(solver.xs) - plan_xs)) <= 1e-8
    assert np.max(np.abs(np.array(solver.us) - plan_us)) <= 1e-8


@pytest.mark.parametrize("solver", ["fddp", "csqp"])
def test_the_benchs_loop_floor_solves_the_very_problem_of_each_step(solver):
    """The bench's closed-loop floor (bare solves beside the law's along 1 kHz): it solves
    what each step solved, so its controls equal the law's plan at every step (CSQP's ADMM
    duals too, as its twin solver takes every solve, the cold first one included)."""
    from stack.bench.mpc import loop_floor

    row = loop_floor(solver, 0.02)
    assert row["solver"] == solver and row["filter"] == "qp"
    assert row["steps"] == 20  # 21 steps (t = 0 … 20 ms), the first (cold) one not timed
    assert row["floor_apart"] <= 1e-12
    assert row["floor_us"] > 0 and row["step_us"] > 0


def test_the_benchs_yardstick_times_iterations_at_a_converged_plan():
    """The bench's yardstick (issue 28's pre-filing measure, Panda reaching by FDDP, rebuilt)
    times one iteration from a plan that met FDDP's stop, as "warm-started" meant there: the
    timed iterations barely move it (measured 1.5e-4 N·m)."""
    from stack.bench.mpc import filing_yardstick

    row = filing_yardstick(5)
    assert row["converged"] and row["iters_to_converge"] < 100
    assert row["apart_after"] <= 1e-3  # [N·m]


def test_a_warm_start_is_nearer_the_solution_than_a_cold_one(ur5_reach):
    """At states of the run where the torques bind: the problem of step k − 1 solved to
    convergence, its plan shifted to step k (the law's warm start) against the cold start.
    After the one iteration a real-time step does, the warm start's cost is at most 5 % above
    the cold start's converged one (often below: that is a local optimum the shifted plan
    need not fall into), the cold start's more than twice it.

    (Iterations to Box-FDDP's 1e-9 stop are not fewer from the warm start here: where
    controls sit on their bounds it takes tens from either, its active set settling one knot
    at a time, measured 35, 39, 25, 78 warm against 40, 50, 35, 35 cold.)"""
    import crocoddyl

    setup, log = ur5_reach
    law = setup.controller
    ref = setup.reference

    def solved(k, start, iters):
        t, x = float(log.t[k]), np.concatenate([log.q[k], log.v[k]])
        law.mpc.set_references(*law._ahead(t, ref.at(k)))
        law.mpc.set_state(x)
        solver = crocoddyl.SolverBoxFDDP(law.mpc.problem)
        solver.solve(*(start or law.mpc.cold_start(x)), iters, False)
        return solver

    for k in (10, 20, 30, 40):
        before = solved(k - 1, None, 200)
        law._plan = (float(log.t[k - 1]), np.array(before.xs), np.array(before.us),
                     np.array(before.K))
        x = np.concatenate([log.q[k], log.v[k]])
        warm = law._warm_start(float(log.t[k]), x)
        best = solved(k, None, 200).cost
        one_warm, one_cold = solved(k, warm, 1).cost, solved(k, None, 1).cost
        assert one_warm <= 1.05 * best and one_cold > 2 * best, (
            k, one_warm, one_cold, best)


def test_a_warm_start_takes_fewer_iterations_than_a_cold_one():
    """Where no torque sits on its bound (mpc-panda-circle at the URDF's limits): at four
    states of the run, the problem of step k − 1 solved to convergence and shifted to step k
    (the law's warm start) converges in fewer Box-FDDP iterations (to its 1e-9 stop) than the
    cold start of the same problem, to the same cost (1e-6 relative)."""
    import crocoddyl

    setup = build(preset("mpc-panda-circle").replace(mpc_solver="fddp", limit_scale=1.0,
                                                     duration=0.5))
    log = simulate_setup(setup)
    law, ref = setup.controller, setup.reference

    def solved(k, start):
        t, x = float(log.t[k]), np.concatenate([log.q[k], log.v[k]])
        law.mpc.set_references(*law._ahead(t, ref.at(k)))
        law.mpc.set_state(x)
        solver = crocoddyl.SolverBoxFDDP(law.mpc.problem)
        solver.solve(*(start or law.mpc.cold_start(x)), 200, False)
        return solver

    for k in (10, 50, 100, 200):
        before = solved(k - 1, None)
        law._plan = (float(log.t[k - 1]), np.array(before.xs), np.array(before.us),
                     np.array(before.K))
        warm = solved(k, law._warm_start(float(log.t[k]), np.concatenate([log.q[k],
                                                                          log.v[k]])))
        cold = solved(k, None)
        assert warm.iter < cold.iter < 200, (k, warm.iter, cold.iter)
        assert abs(warm.cost - cold.cost) <= 1e-6 * cold.cost


def test_csqp_keeps_its_constraints_within_its_tolerance():
    """CSQP from a start beyond the velocity limits: the first knot (the measured state) is
    unconstrained, the next knots' bounds widen to the excess (so the QP stays feasible),
    and a solve to convergence breaks no constraint by more than its tolerance."""
    robot = stack.load_robot("ur5")
    limits = JointLimits.of(robot, scale=0.3)
    law = make_controller("mpc", robot, space="joint", horizon=10, solver="csqp", iters=20,
                          limits=limits)
    law.reset(0.002)
    first, second = (law.mpc.models[i].differential.constraints.constraints for i in (0, 1))
    assert [c.key() for c in first] == ["torque"]
    assert sorted(c.key() for c in second) == ["state", "torque"]
    v0 = 1.2 * law.kept.v_max * np.array([1, -1, 1, -1, 1, -1])
    ref = Reference(robot.home, np.zeros(6), np.zeros(6))
    law.compute(0.0, robot.home, v0, ref)
    for k in range(1, 4):
        law.compute(k * 0.002, robot.home, v0 * 0.9, ref)
        assert law.solver.constraint_norm <= CSQP_TOLERANCE
    _, xs, us = law.plan()
    assert np.all(np.abs(us) <= law.kept.tau_max + CSQP_TOLERANCE)
    assert np.all(np.abs(xs[RELAX + 1:, 6:]) <= law.kept.v_max + CSQP_TOLERANCE)


def test_csqp_from_outside_the_limits_does_not_abort_the_process(tmp_path):
    """The abort seen in the issue (a crocoddyl::Exception out of CSQP's OpenMP line search):
    a run started beyond the velocity limits in a child process ends normally."""
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "track.py"), "--robot", "ur5", "--space",
         "joint", "--trajectory", "sine", "--controller", "mpc", "--mpc-solver", "csqp",
         "--horizon", "8", "--limit-scale", "0.3", "--v0", "0.9,-0.9,0.9,-0.9,0.9,-0.9",
         "--dt", "0.002", "--duration", "0.06", "--no-plot", "--quiet", "--out", str(out)],
        capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["solver"]["law"] == "mpc" and summary["solver"]["solves"] == 31


def _steady(log, t0=20.0):
    e = np.linalg.norm(log.q_ref - log.q, axis=1)
    return float(np.sqrt(np.mean(e[log.t >= t0] ** 2))), e


def test_mpc_e6_steady_error_within_twice_computed_torques():
    mpc, _ = run(preset("mpc-e6").replace(duration=25.0))
    ct, _ = run(preset("report-e6").replace(duration=25.0))
    assert mpc.divergence is None
    assert _steady(mpc)[0] <= 2.0 * _steady(ct)[0]


def test_mpc_stable_under_a_mismatched_plant():
    """--mismatch 1.3 0.5 (the plant only): the run stays bounded, its error over the last
    10 s below 0.05 rad (measured 0.02 over 30 s) and a fraction of computed torque's
    (0.93 rad RMS measured there)."""
    mismatch = dict(mass_scale=1.3, payload=0.5, duration=25.0)
    mpc, _ = run(preset("mpc-e6").replace(**mismatch))
    ct, _ = run(preset("report-e6").replace(**mismatch))
    assert mpc.divergence is None
    rms, e = _steady(mpc, 15.0)
    assert e[mpc.t >= 15.0].max() < 0.05
    assert rms < 0.1 * _steady(ct, 15.0)[0]


def test_the_record_reaches_the_run_files(tmp_path, ur5_reach):
    setup, log = ur5_reach
    log.save(tmp_path)
    with np.load(tmp_path / "log.npz") as npz:
        for name in ("mpc_solve_us", "mpc_iterations", "mpc_cost", "mpc_stop", "mpc_violation",
                     "mpc_step_length"):
            assert len(npz[name]) == len(log.t)
        # each solve's last step length is one of Box-FDDP's trials, 2⁻ᵏ for k = 0…9
        k = -np.log2(npz["mpc_step_length"])
        assert np.all(k == np.round(k)) and k.min() >= 0 and k.max() <= 9
        full = float(np.mean(npz["mpc_step_length"] == 1.0))
    block = json.loads((tmp_path / "summary.json").read_text())["solver"]
    assert block["full_steps"] == full
    assert block["solves"] == len(log.t) and block["horizon"] == 10
    assert block["iterations"]["max"] == FIRST_ITERS or block["iterations"]["max"] >= 1


class _NaNAfter:
    """The law's solver, whose ``n``-th solve leaves a plan that is not finite."""

    def __init__(self, solver, n):
        self._solver, self._n, self._calls = solver, n, 0

    def __getattr__(self, name):
        return getattr(self._solver, name)

    def solve(self, *args):
        self._calls += 1
        done = self._solver.solve(*args)
        if self._calls == self._n:
            us = list(self._solver.us)
            us[0] = np.full_like(us[0], np.nan)
            self._solver.us = us
        return done


class _NaNKernelAfter:
    """The law's compiled solve, whose ``n``-th solve reports a plan that is not finite."""

    def __init__(self, kernel, n):
        self._kernel, self._n, self._calls = kernel, n, 0

    def __getattr__(self, name):
        return getattr(self._kernel, name)

    def _result(self, result):
        self._calls += 1
        if self._calls != self._n:
            return result
        u0, *figures, finite, speed = result
        return (np.full_like(u0, np.nan), *figures, False, speed)

    def solve(self, *args):
        return self._result(self._kernel.solve(*args))

    def solve_ahead(self, *args):
        return self._result(self._kernel.solve_ahead(*args))


@pytest.mark.parametrize("backend", ["python", "auto"])
def test_a_diverging_solve_stops_the_run_and_keeps_its_log(backend):
    setup = build(preset("mpc-ur5-reach").replace(duration=0.05, horizon=5, backend=backend))
    law = setup.controller
    if law.step_kernel is None:  # (python; or auto on an install without the kernels)
        law.solver = _NaNAfter(law.solver, 10)
    else:  # (the compiled solve checks its plan in C++: its verdict is what the law reads)
        law.step_kernel = _NaNKernelAfter(law.step_kernel, 10)
    log = simulate_setup(setup)
    assert log.divergence is not None and "not finite" in log.divergence["cause"]
    assert len(log.t) == 9 and len(log.diagnostics["mpc_solved"]) == 10


@pytest.mark.parametrize("flags, words", [
    (["--horizon", "0"], "whole number of knots ≥ 1"),
    (["--horizon", "-3"], "whole number of knots ≥ 1"),
    (["--knot-dt", "0"], "positive time"),
    (["--knot-dt", "-0.01"], "positive time"),
    (["--mpc-solver", "ipopt"], "valid solvers: fddp, ddp, csqp"),
    (["--mpc-every", "26"], "give 1 … 25"),
])
def test_bad_options_exit_2_with_one_line(flags, words):
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "track.py"), "--robot", "ur5", "--controller",
         "mpc", *flags, "--duration", "0.01", "--no-plot", "--quiet"],
        capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def test_mpc_options_refused_for_another_law():
    with pytest.raises(stack.errors.InvalidArgument, match="--horizon"):
        build(Scenario(controller="computed-torque", space="joint", horizon=5))


@pytest.mark.parametrize("robot, space", [("two_link", "task"), ("ur5", "joint")])
def test_interactive_mpc_plans_toward_the_moved_target(robot, space):
    """--interactive --controller mpc: the law reads the live reference ahead, so after the
    target slider moves, every knot's reference is the live reference at its time, and the
    arm reaches the new target."""
    from stack.live.session import LiveSession

    s = LiveSession(build(Scenario(robot=robot, space=space, controller="mpc",
                                   duration=0.5)))
    s.advance_to(0.2)
    step = np.zeros(len(s.target))
    step[0] = 0.05 if space == "task" else 0.3
    assert s.set_target(s.target + step).accepted
    s.advance_to(s.t + s.dt)  # one solve after the move
    c = s.controller
    t_solve = s.t - s.dt
    for i, knot in enumerate(c.mpc.models):
        expected = s.reference.at(t_solve + c.mpc.times[i])
        costs = knot.differential.costs.costs
        name = "posture" if space == "task" else "track"
        x_ref = costs[name].cost.residual.reference
        assert np.allclose(x_ref[: s.robot.nq], expected.q, atol=1e-12)
    s.advance_to(4.0)
    if space == "task":
        assert np.linalg.norm(s.task.x(s.q) - s.target) < 1e-3  # [m]
    else:
        assert np.linalg.norm(s.q - s.target) < 1e-3  # [rad]
    assert s.divergence is None


def test_the_limit_filter_keeps_the_next_steps_limits_and_is_the_nearest_torque():
    """The filter (filter.py) returns a command that keeps the limits unchanged; one that
    would pass a velocity limit within the next period becomes the torque whose acceleration
    keeps every bound, and no feasible torque sampled in the box is nearer to the command
    in the inertia metric (τ − u)ᵀ M⁻¹ (τ − u)."""
    import pinocchio as pin

    from stack.controllers.mpc.filter import LimitFilter
    from stack.model.limits import acceleration_bounds
    from stack.model.robot import load_robot

    robot = load_robot("ur5")
    limits = JointLimits.of(robot, scale=0.3)
    f = LimitFilter(robot, limits)
    dt = 0.002
    f.reset(dt)
    rng = np.random.default_rng(3)
    model, data = robot.model, robot.model.createData()
    q = robot.home.copy()
    for _ in range(20):
        v = rng.uniform(-0.9, 0.9, robot.nv) * limits.v_max
        n = pin.nonLinearEffects(model, data, q, v)
        quiet = np.clip(n, -0.9 * limits.tau_max, 0.9 * limits.tau_max)  # a ≈ 0: keeps all
        assert np.array_equal(f.filter(0.0, q, v, quiet), quiet)
        u = np.clip(n + rng.uniform(-1, 1, robot.nv) * 5 * limits.tau_max,
                    -limits.tau_max, limits.tau_max)
        tau = f.filter(0.0, q, v, u)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        a = np.linalg.solve(M, tau - n)
        lo, hi = acceleration_bounds(q, v, dt, f.kept)
        assert np.all(a >= lo - 1e-6) and np.all(a <= hi + 1e-6)
        assert np.all(np.abs(tau) <= limits.tau_max + 1e-9)
        for _ in range(200):  # feasible candidates: none nearer the command
            b = rng.uniform(lo, hi)
            cand = M @ b + n
            if np.all(np.abs(cand) <= limits.tau_max):
                d_tau = (tau - u) @ np.linalg.solve(M, tau - u)
                assert d_tau <= (cand - u) @ np.linalg.solve(M, cand - u) + 1e-6
