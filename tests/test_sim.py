"""The plant, the integrators and the closed-loop runner, against physics and hand computations."""

import json
import tracemalloc

import numpy as np
import pytest
import report_model as rm

from stack.controllers import Controller, make_controller
from stack.output.log import load_csv
from stack.presets import preset
from stack.reference import ReferenceArrays
from stack.scenario import run
from stack.sim import Friction, Mismatch, Plant, simulate, time_grid


class Constant(Controller):
    """τ = a constant vector (zeros: the passive arm)."""

    name = "constant"
    command = "torque"

    def __init__(self, robot, tau=None):
        super().__init__(robot)
        self.tau = np.zeros(robot.nv) if tau is None else np.asarray(tau, dtype=float)

    def compute(self, t, q, v, ref):
        return self.tau.copy()


class NaNAfter(Controller):
    """Zero torque until t_nan [s], NaN from then on."""

    name = "nan-after"

    def __init__(self, robot, t_nan):
        super().__init__(robot)
        self.t_nan = t_nan

    def compute(self, t, q, v, ref):
        return np.full(self.robot.nv, np.nan) if t >= self.t_nan - 1e-12 else np.zeros(2)


class PositiveFeedback(Controller):
    """τ = +K (q − q_ref) + D v: destabilising feedback, the state grows exponentially."""

    name = "positive-feedback"

    def compute(self, t, q, v, ref):
        return 20.0 * (q - ref.q) + 5.0 * v


def still_reference(t, nv=2, q=0.0):
    z = np.zeros((len(t), nv))
    return ReferenceArrays(z + q, z, z)


def energies(plant, log):
    return np.array([plant.energy(q, v) for q, v in zip(log.q, log.v)])


# ---------------------------------------------------------------- energy


def test_passive_rk4_conserves_energy(two_link):
    # No input, no friction: the Lagrangian system conserves E = T + V exactly. RK4's global
    # error is O(dt⁴): with dt = 1 ms and the arm's fastest time scale ~0.1 s the drift in E
    # over 10 s is ~(dt/0.1 s)⁴·(10 s/0.1 s)·E ≈ 1e-6·E at worst; bound: relative 1e-6.
    plant = Plant(two_link, torque_limit="none")
    t = time_grid(10.0, 1e-3)
    log = simulate(
        Constant(two_link),
        plant,
        still_reference(t),
        t,
        [0.3, 0.5],
        [1.0, -1.0],
        integrator="rk4",
    )
    assert len(log.t) == 10001 and not log.diverged
    E = energies(plant, log)
    # E(0) by hand: T = ½ vᵀM v with the closed-form M, V = Σ m g z over the two point masses
    # (z their height above the base, where Pinocchio puts the potential's zero)
    q0, v0 = np.array([0.3, 0.5]), np.array([1.0, -1.0])
    heights = [0.5 * np.sin(0.3), 0.5 * np.sin(0.3) + 0.4 * np.sin(0.8)]
    E0 = 0.5 * v0 @ rm.inertia(q0) @ v0 + rm.G * (2.0 * heights[0] + 1.0 * heights[1])
    np.testing.assert_allclose(E[0], E0, rtol=1e-12)
    assert np.max(np.abs(E - E[0])) / abs(E[0]) < 1e-6
    # and the motion is not trivial: the arm swings through a large range
    assert np.ptp(log.q[:, 1]) > 1.0


@pytest.mark.parametrize("integrator", ["semi-implicit", "rk4"])
def test_viscous_friction_never_increases_energy(two_link, integrator):
    # dE/dt = −vᵀ b v ≤ 0. Per step the dissipation b|v|²dt dominates the integrator's own
    # energy error (RK4: relative 1e-8 over 10 s, previous test; semi-implicit: bounded O(dt)
    # oscillation, no drift); measured, every step loses ≥ 8e-6 J. Tolerance for a step that
    # gains: 1e-9 J.
    plant = Plant(two_link, torque_limit="none", friction=Friction.make(2, b=0.5))
    t = time_grid(5.0, 1e-3)
    log = simulate(
        Constant(two_link),
        plant,
        still_reference(t),
        t,
        [0.3, 0.5],
        [1.0, -1.0],
        integrator=integrator,
    )
    E = energies(plant, log)
    assert np.max(np.diff(E)) < 1e-9
    assert E[0] - E[-1] > 10.0  # it does dissipate: most of the 25 J above the rest state


# ---------------------------------------------------------------- dynamics


def test_aba_matches_closed_form_dynamics(two_link, rng):
    # q̈ = M⁻¹(τ − n) with the report's closed forms; rounding only: |Δq̈| ≤ 1e-10 (1 + |q̈|).
    plant = Plant(two_link, torque_limit="none")
    b, c = np.array([0.5, 0.3]), np.array([0.2, 0.1])
    plant_f = Plant(two_link, torque_limit="none", friction=Friction.make(2, b, c))
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 2)
        v = rng.uniform(-3, 3, 2)
        tau = rng.uniform(-20, 20, 2)
        M, n = rm.inertia(q), rm.coriolis(q, v) + rm.gravity(q)
        a = np.linalg.solve(M, tau - n)
        np.testing.assert_allclose(
            plant.acceleration(q, v, tau), a, rtol=0, atol=1e-10 * (1 + abs(a).max())
        )
        a_f = np.linalg.solve(M, tau - b * v - c * np.sign(v) - n)
        np.testing.assert_allclose(
            plant_f.acceleration(q, v, tau), a_f, rtol=0, atol=1e-10 * (1 + abs(a_f).max())
        )


def sine_reference(t):
    """The report's joint sine, written out by hand (NOTES.md), with its exact derivatives."""
    q = np.c_[np.pi / 2 * np.sin(0.2 * t), np.pi / 3 - np.pi / 4 * np.cos(0.5 * t)]
    v = np.c_[np.pi / 2 * 0.2 * np.cos(0.2 * t), np.pi / 4 * 0.5 * np.sin(0.5 * t)]
    a = np.c_[-np.pi / 2 * 0.04 * np.sin(0.2 * t), np.pi / 4 * 0.25 * np.cos(0.5 * t)]
    return q, v, a


def test_report_integrator_is_the_reports_loop_on_e6():
    # E6 by the report's own loop: τ = M(q̈_d + Kd q̃̇ + Kp q̃) + n with the closed forms,
    # q̈ = M⁻¹(τ − n), q̇ₖ₊₁ = q̇ₖ + q̈ dt, qₖ₊₁ = qₖ + q̇ₖ dt + ½ q̈ dt². Same arithmetic up to
    # rounding and a stable loop: agreement to 1e-12 on every row (|τ| ≤ ~20 N·m).
    log, _ = run(preset("report-e6"))
    dt, kp, kd = 0.01, 4.0, 4.0
    t = np.arange(3001) * dt
    qd, vd, ad = sine_reference(t)
    q, v = np.array([0.0, np.pi / 12]), np.zeros(2)
    Q, V, T = [], [], []
    for k in range(len(t)):
        M, n = rm.inertia(q), rm.coriolis(q, v) + rm.gravity(q)
        tau = M @ (ad[k] + kd * (vd[k] - v) + kp * (qd[k] - q)) + n
        Q.append(q)
        V.append(v)
        T.append(tau)
        a = np.linalg.solve(M, tau - n)
        q, v = q + v * dt + 0.5 * a * dt * dt, v + a * dt
    assert len(log.t) == 3001
    np.testing.assert_allclose(log.t, t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(log.q_ref, qd, rtol=0, atol=1e-14)
    np.testing.assert_allclose(log.q, np.array(Q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(log.v, np.array(V), rtol=0, atol=1e-12)
    np.testing.assert_allclose(log.tau, np.array(T), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(log.tau, log.tau_cmd)  # the preset has no torque limit


# ---------------------------------------------------------------- saturation, mismatch


def test_torque_saturation(two_link):
    # Computed torque on the sine needs ≈ 18 N·m at joint 1 against gravity: a 5 N·m limit
    # saturates. Applied |τ| ≤ 5 on every row, the command exceeds it, and saturated_time is
    # dt × (rows with any |τ_cmd| > limit).
    t = time_grid(3.0, 0.01)
    q, v, a = sine_reference(t)
    plant = Plant(two_link, torque_limit=5.0)
    log = simulate(
        make_controller("computed-torque", two_link),
        plant,
        ReferenceArrays(q, v, a),
        t,
        [0.0, np.pi / 12],
    )
    assert np.max(np.abs(log.tau)) <= 5.0
    assert np.max(np.abs(log.tau_cmd)) > 10.0
    over = np.any(np.abs(log.tau_cmd) > 5.0, axis=1)
    # where the command is inside the limit it is applied unchanged
    np.testing.assert_array_equal(log.tau[~over], log.tau_cmd[~over])
    np.testing.assert_array_equal(log.tau[over], np.clip(log.tau_cmd[over], -5, 5))
    m = log.metrics()
    assert m["saturated_time"] > 0
    held = over[:-1]  # the last row's command is computed at t_N and never applied
    assert m["saturated_time"] == pytest.approx(0.01 * np.count_nonzero(held), abs=1e-12)


def test_mismatch_changes_the_plant_not_the_controller(two_link, rng):
    masses = [two_link.model.inertias[j].mass for j in (1, 2)]
    plant = Plant(two_link, torque_limit="none", mismatch=Mismatch(1.5, 0.5))
    controller = make_controller("computed-torque", two_link)
    # the plant: m1 = 1.5·2 = 3 kg, m2 = 1.5·1 kg + 0.5 kg payload at the tip = 2 kg (the
    # report's link-2 mass is a point at the tip, so payload and link mass add)
    assert [plant.model.inertias[j].mass for j in (1, 2)] == pytest.approx([3.0, 2.0])
    # the robot and the controller's model are untouched
    assert controller.model is two_link.model
    assert [two_link.model.inertias[j].mass for j in (1, 2)] == masses == [2.0, 1.0]
    for _ in range(20):
        q, v, tau = rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2), rng.uniform(-20, 20, 2)
        n = rm.coriolis(q, v, m2=2.0) + rm.gravity(q, m1=3.0, m2=2.0)
        a = np.linalg.solve(rm.inertia(q, m1=3.0, m2=2.0), tau - n)
        np.testing.assert_allclose(
            plant.acceleration(q, v, tau), a, atol=1e-10 * (1 + abs(a).max())
        )
    # E6 with a 50 % heavier arm and payload: computed torque no longer cancels the dynamics;
    # the nominal run ends within 1.1e-4 rad (ZOH residual), the mismatched one far outside.
    nominal, _ = run(preset("report-e6").replace(duration=10.0))
    heavy, setup = run(preset("report-e6").replace(duration=10.0, mass_scale=1.5, payload=0.5))
    assert setup.controller.model is setup.robot.model is not setup.plant.model
    assert heavy.settings["mismatch"] == {"mass_scale": 1.5, "payload": 0.5}
    e_nom = np.linalg.norm(nominal.q_ref - nominal.q, axis=1)
    e_heavy = np.linalg.norm(heavy.q_ref - heavy.q, axis=1)
    assert e_nom[-100:].max() < 2e-4
    assert e_heavy[-100:].max() > 10 * e_nom[-100:].max()
    np.testing.assert_array_equal(nominal.t, heavy.t)
    np.testing.assert_array_equal(nominal.q[0], heavy.q[0])  # same start, then they part


# ---------------------------------------------------------------- divergence


def test_nan_command_is_caught_and_the_partial_log_saved(two_link, tmp_path):
    t = time_grid(2.0, 0.01)
    log = simulate(
        NaNAfter(two_link, 0.5),
        Plant(two_link, torque_limit="none"),
        still_reference(t),
        t,
        [0.0, 0.0],
    )
    # rows 0..50: the last row holds the state at t = 0.5 s and the NaN command never applied
    assert log.diverged and log.divergence["time"] == pytest.approx(0.5)
    assert "NaN" in log.divergence["cause"] and "torque" in log.divergence["cause"]
    assert len(log.t) == 51 and log.t[-1] == pytest.approx(0.5)
    assert np.all(np.isfinite(log.q)) and np.all(np.isfinite(log.v))
    assert np.all(np.isfinite(log.tau[:-1])) and np.all(np.isnan(log.tau_cmd[-1]))
    # the arm was falling freely under gravity until then: 0.5 s of passive motion
    assert log.q[-1, 0] < -1.0
    log.save(tmp_path)
    table = load_csv(tmp_path / "log.csv")
    assert len(table["t"]) == 51
    np.testing.assert_array_equal(table["q1"], log.q[:, 0])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["metrics"]["diverged"] is True
    assert summary["divergence"]["time"] == pytest.approx(0.5)
    assert summary["steps"] == 51
    joint = summary["metrics"]["joint"]
    assert joint["final"] == pytest.approx(np.linalg.norm(log.q[-1]))
    # the effort of the torque actually applied (zero here) is a number, not null
    assert summary["metrics"]["effort"] == 0.0


def test_unstable_feedback_is_caught_at_the_state_bound(two_link_no_g):
    # τ = +20 (q − q_ref) + 5 v: positive feedback, |q| grows exponentially until it leaves
    # the runner's bound 1e3; the log stops at the last bounded state, with no NaN before.
    t = time_grid(60.0, 0.01)
    log = simulate(
        PositiveFeedback(two_link_no_g),
        Plant(two_link_no_g, torque_limit="none"),
        still_reference(t),
        t,
        [0.01, 0.0],
        integrator="report",
    )
    assert log.diverged and "state" in log.divergence["cause"]
    rows = len(log.t)
    assert 10 < rows < len(t)
    for name in ("q", "v", "tau", "tau_cmd"):
        assert np.all(np.isfinite(getattr(log, name)))
    assert np.all(np.abs(log.q) < 1e3) and np.all(np.abs(log.v) < 1e3)
    assert log.divergence["time"] == pytest.approx(log.t[-1] + 0.01)
    assert np.max(np.abs(np.r_[log.q[-1], log.v[-1]])) > 10  # it was on its way out


# ---------------------------------------------------------------- position limits


def test_position_limits_stop_the_joint(two_link_no_g):
    # a constant 2 N·m on joint 2 of the g = 0 arm spins it past 2π within ~1 s; with limits on
    # it stops there: q2 never exceeds the limit, sits on it, and its velocity into it is 0.
    hi = two_link_no_g.q_upper[1]
    assert hi == pytest.approx(2 * np.pi)
    t = time_grid(3.0, 1e-3)
    args = (still_reference(t), t, [0.0, 0.0])
    free = simulate(
        Constant(two_link_no_g, [0.0, 2.0]), Plant(two_link_no_g, torque_limit="none"), *args
    )
    assert free.q[:, 1].max() > hi + 1.0
    stop = simulate(
        Constant(two_link_no_g, [0.0, 2.0]),
        Plant(two_link_no_g, torque_limit="none", position_limits=True),
        *args,
    )
    lo = two_link_no_g.q_lower
    assert np.all(stop.q <= two_link_no_g.q_upper) and np.all(stop.q >= lo)
    at_limit = stop.q[:, 1] == hi
    first = np.argmax(at_limit)
    assert at_limit.any() and at_limit[first:].all()  # it stays on the stop
    assert np.all(stop.v[first:, 1] == 0.0)


# ---------------------------------------------------------------- memory


def _traced_run(robot, duration):
    t = time_grid(duration, 0.01)
    q, v, a = sine_reference(t)
    reference = ReferenceArrays(q, v, a)
    controller, plant = make_controller("computed-torque", robot), Plant(robot)
    simulate(controller, plant, reference, t, [0.0, 0.2])  # warm caches
    tracemalloc.start()
    log = simulate(controller, plant, reference, t, [0.0, 0.2])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    arrays = sum(x.nbytes for x in (log.q, log.v, log.tau, log.tau_cmd))
    return peak, arrays


def test_memory_is_the_preallocated_log_only(two_link):
    # The runner allocates the log's arrays once (4 × N × 2 doubles = 64 B per step); anything
    # else is per-step garbage freed at once. Measured overhead ≈ 3 kB: bound 32 kB, and a
    # 2× longer run peaks at < 2.1× (2× from the arrays plus the constant overhead).
    peak1, arrays1 = _traced_run(two_link, 10.0)
    peak2, arrays2 = _traced_run(two_link, 20.0)
    assert arrays2 == pytest.approx(2 * arrays1, rel=1e-3)
    assert peak1 - arrays1 < 32_000 and peak2 - arrays2 < 32_000
    assert peak2 / peak1 < 2.1


def test_mismatch_is_validated_even_when_it_changes_nothing(two_link):
    from stack.errors import InvalidArgument

    with pytest.raises(InvalidArgument, match="a scalar or 2 values"):
        Plant(two_link, mismatch=Mismatch(mass_scale=(1.0, 1.0, 1.0)))


# ----------------------------------------------------------------- thinning, bounds, interrupts
def test_a_thinned_run_in_blocks_keeps_every_nth_row_and_the_full_metrics(monkeypatch):
    from stack.scenario import Scenario, run
    from stack.sim import runner

    full, _ = run(Scenario(space="task", duration=5.0))
    monkeypatch.setattr(runner, "BLOCK", 64)  # 501 steps in 8 blocks
    thin, setup = run(Scenario(space="task", duration=5.0, log_every=10))
    rows = np.arange(0, 501, 10)  # 0, 10, ..., 500 (the last step is one of them)
    np.testing.assert_array_equal(thin.t, full.t[rows])
    for name in ("q", "v", "tau", "tau_cmd", "x", "x_ref", "q_ref"):
        np.testing.assert_array_equal(getattr(thin, name), getattr(full, name)[rows])
    a, b = full.metrics(), thin.metrics()
    for space in ("joint", "task"):
        for key, value in a[space].items():
            assert b[space][key] == pytest.approx(value, rel=1e-12), (space, key)
    for key in ("settling_time", "effort", "saturated_time", "diverged"):
        assert b[key] == pytest.approx(a[key], rel=1e-12), key
    assert thin.settings["steps"] == 501 and thin.settings["logged_rows"] == 51


def test_a_huge_command_diverges_where_it_starts(two_link):
    # kp = 1e300: the command is ~1e299 N·m from t = 0 while the URDF's limits clip what is
    # applied; the run used to end 'diverged at the last step'
    from stack.scenario import Scenario, run

    log, _ = run(Scenario(space="joint", controller="pd-gravity", kp=1e300, duration=2.0))
    assert log.diverged and log.divergence["time"] == 0.0
    assert "torque command left the bound |τ| < 1e+09 N·m" in log.divergence["cause"]
    assert len(log.t) == 1


def test_an_interrupt_keeps_every_step_done(two_link):
    from stack.errors import RunInterrupted

    t = time_grid(5.0, 0.01)
    q, v, a = sine_reference(t)
    controller = make_controller("computed-torque", two_link, backend="python")
    calls = {"n": 0}
    body = controller.compute

    def interrupted_at_step_200(*args):
        calls["n"] += 1
        if calls["n"] == 201:
            raise KeyboardInterrupt
        return body(*args)

    controller.compute = interrupted_at_step_200  # (the Python backend's step is compute)
    with pytest.raises(RunInterrupted) as info:
        simulate(controller, Plant(two_link), ReferenceArrays(q, v, a), t, [0.0, 0.2])
    log = info.value.log
    assert len(log.t) == 200 and np.all(np.isfinite(log.q))
    assert log.interrupted == {"time": pytest.approx(1.99), "duration": 5.0}
    assert log.summary()["interruption"]["time"] == pytest.approx(1.99)
