"""The report's experiments E1–E12: each preset's tracking error against a physical bound."""

import numpy as np
import pytest
import report_model as rm

from stack.controllers.task import TaskPDGravity
from stack.presets import PRESETS, preset
from stack.reference import ReferenceArrays
from stack.scenario import run
from stack.sim import Plant, simulate, time_grid
from stack.task_space import TaskSpace

REPORT = [name for name in PRESETS if name.startswith("report-")]


@pytest.fixture(scope="module")
def runs():
    """Every report preset run once: name → (log, setup)."""
    return {name: run(preset(name)) for name in REPORT}


def joint_error(log):
    return log.q_ref - log.q


def task_norm(log):
    return np.linalg.norm(log.x_ref - log.x, axis=1)


def test_every_experiment_is_a_preset(runs):
    assert sorted(REPORT) == sorted(f"report-e{i}" for i in range(1, 13))
    for name, (log, setup) in runs.items():
        assert not log.diverged, name
        assert setup.settings["preset"] == name
        assert log.settings["integrator"] == "report"
        assert setup.plant.torque_limit is None


def hold_residual(reference, dt):
    """rₖ = q_d(tₖ₊₁) − q_d(tₖ) − q̇_d(tₖ) dt: what the kinematic update misses per step."""
    return reference.q[1:] - reference.q[:-1] - reference.v[:-1] * dt


def test_e1_open_loop_keeps_the_offset(runs):
    # qₖ₊₁ = qₖ + q̇_d(tₖ) dt ⇒ eₖ = 0.1 + Σ_{j<k} rⱼ. For the cubic, q̇_d is quadratic, so the
    # left Riemann sum's error is exact: eₖ = 0.1 + (dt/2) q̇_d(tₖ) + tₖ dt² Δq/tf³ (q⃛_d =
    # −12Δq/tf³). At tf: 0.1 + dt²Δq/tf² per joint — the offset stays, |e| ≈ 0.1·√2 rad.
    log, setup = runs["report-e1"]
    ref, dt, tf = setup.reference, 0.1, 8.0
    dq = ref.q[-1] - ref.q[0]
    predicted = 0.1 + 0.5 * dt * ref.v + log.t[:, None] * dt**2 * dq / tf**3
    np.testing.assert_allclose(joint_error(log), predicted, rtol=0, atol=1e-12)
    np.testing.assert_allclose(joint_error(log)[-1], 0.1 + dt**2 * dq / tf**2, atol=1e-12)
    assert np.linalg.norm(joint_error(log)[-1]) == pytest.approx(0.1 * np.sqrt(2), abs=5e-4)


def test_e2_p_control_removes_the_offset(runs):
    # eₖ₊₁ = (1 − λ dt) eₖ + rₖ exactly (λ = 4, dt = 0.1 → 0.6), so
    # |e_N| ≤ 0.6^N |e0| + max|rₖ| / (1 − 0.6) (rₖ = ½ q̈_d dt² + ⅙ q⃛_d dt³ ≈ 1e-3 rad).
    log, setup = runs["report-e2"]
    e, r = joint_error(log), hold_residual(setup.reference, 0.1)
    np.testing.assert_allclose(e[1:], 0.6 * e[:-1] + r, rtol=0, atol=1e-14)
    bound = 0.6 ** (len(e) - 1) * np.linalg.norm(e[0]) + np.linalg.norm(r, axis=1).max() / 0.4
    assert np.linalg.norm(e[-1]) < bound
    e1_final = joint_error(runs["report-e1"][0])[-1]
    assert np.linalg.norm(e[-1]) < np.linalg.norm(e1_final) / 50  # measured 2.0e-3 vs 0.14


def test_e3_pi_is_the_reports_loop(runs):
    # the report's kinematic PI, written out: Iₖ = Iₖ₋₁ + eₖ dt (before use),
    # q̇ = q̇_d + Kp eₖ + Ki Iₖ, qₖ₊₁ = qₖ + q̇ dt, with Kp = 4, Ki = 1. Final error: the integral
    # adds a slow mode but the offset is removed: < 5e-3 rad (a twentieth of E1's 0.1).
    log, setup = runs["report-e3"]
    ref, dt = setup.reference, 0.1
    q, integral = ref.q[0] - 0.1, np.zeros(2)
    for k in range(len(log.t)):
        np.testing.assert_allclose(log.q[k], q, rtol=0, atol=1e-13)
        e = ref.q[k] - q
        integral = integral + e * dt
        qdot = ref.v[k] + 4.0 * e + 1.0 * integral
        np.testing.assert_allclose(log.v[k], qdot, rtol=0, atol=1e-13)
        q = q + qdot * dt
    assert np.linalg.norm(joint_error(log)[-1]) < 5e-3


def test_e4_resolved_rate_tracks_the_line(runs):
    # In task space eₖ₊₁ = 0.6 eₖ + r̃ₖ − ½ J̇(qₖ, uₖ)uₖ dt² + O(dt³) (the arm moves along a
    # curve: the second-order term of x(q)), so |e_N| ≤ 0.6^N|e0| + max(|r̃| + ½|J̇u u|dt²)/0.4
    # = 8.8e-3 m (measured 5.6e-4 m).
    log, setup = runs["report-e4"]
    ref, task, dt = setup.reference, setup.task, 0.1
    r = ref.x[1:] - ref.x[:-1] - ref.dx[:-1] * dt
    curvature = [
        0.5 * dt**2 * np.linalg.norm(task.dJ_v(q, u)) for q, u in zip(log.q[:-1], log.v[:-1])
    ]
    e = task_norm(log)
    bound = 0.6 ** (len(e) - 1) * e[0] + (np.linalg.norm(r, axis=1) + curvature).max() / 0.4
    assert e[-1] < bound < 1e-2
    assert log.x_ref[-1] == pytest.approx([-1.0, 1.5])


def test_e5_feed_forward_drifts(runs):
    # Started on the sine with a perfect model and g = 0: the only error is the report
    # scheme's first-order drift (∝ dt, see test_controllers); measured 0.0228 rad over 30 s.
    # Bound: grows past 5e-3 (it does drift, open loop) but stays < 0.05 rad.
    log, _ = runs["report-e5"]
    e = np.linalg.norm(joint_error(log), axis=1)
    assert e[0] == 0.0
    assert 5e-3 < e.max() < 0.05


def test_e6_computed_torque_converges(runs):
    # The hold of q̈_d over a step misses ½ q⃛_d dt² of velocity per step, an acceleration
    # disturbance ½ q⃛_d dt; through ë + 4ė + 4e it leaves |e| ≤ ½ max|q⃛_d| dt / Kp
    # = ½·0.099·0.01/4 = 1.24e-4 rad (+10 % for higher-order terms); the start transient
    # (t e^{−2t}) is gone by 30 s. Measured 1.08e-4 rad.
    log, setup = runs["report-e6"]
    jerk = np.hypot(np.pi / 2 * 0.2**3, np.pi / 4 * 0.5**3)
    bound = 1.1 * 0.5 * jerk * 0.01 / 4.0
    e = np.linalg.norm(joint_error(log), axis=1)
    assert e[log.t >= 27].max() < bound < 1e-3
    assert e[0] == pytest.approx(np.pi / 12 - (np.pi / 3 - np.pi / 4))


def test_e7_pid_gravity_error_almost_zero(runs):
    # the uncompensated inertial torque |M q̈_d + c| ≤ 0.117 N·m over an impedance ≥ Kp = 4:
    # |e| ≲ 0.029 rad once settled; final < 1e-2 rad (measured 3.4e-3).
    log, _ = runs["report-e7"]
    e = np.linalg.norm(joint_error(log), axis=1)
    assert e[-1] < 1e-2
    assert e[log.t >= 13.5].max() < 0.117 / 4


def test_e8_backstepping_converges(runs):
    # V = V0 e^{−8t} (k1 = k2 = 4) down to the hold residual ~|x⃛_d| dt/(k1 k2) ~ 1e-6 m;
    # bound 1e-5 m on the final task error (measured 2.1e-6) from 0.49 m.
    log, _ = runs["report-e8"]
    e = task_norm(log)
    assert e[0] == pytest.approx(0.488, abs=1e-3)
    assert e[-1] < 1e-5


def test_e9_task_feed_forward_drifts(runs):
    # open loop on the circle from on it: integration drift only, first order in dt
    # (measured 3.2e-3 m over 30 s); bound: > 1e-4 m (it drifts) and < 1e-2 m.
    log, _ = runs["report-e9"]
    e = task_norm(log)
    assert e[0] < 1e-12
    assert 1e-4 < e.max() < 1e-2


def test_e10_task_computed_torque_converges(runs):
    # task error ë + 4ė + 4e = 0 from 0.49 m, down to the hold residual O(dt |J q⃛|/Kp) ~ 1e-5 m
    # (measured 1.1e-5); bound 1e-4 m.
    log, _ = runs["report-e10"]
    e = task_norm(log)
    assert e[0] == pytest.approx(0.488, abs=1e-3)
    assert e[log.t >= 27].max() < 1e-4


def inertial_force(reference):
    """F_d = J⁻ᵀ(M q̈_d + c) on the reference: the task force the PD must supply (g compensated)."""
    return np.array(
        [
            np.linalg.solve(rm.jacobian(q).T, rm.inertia(q) @ a + rm.coriolis(q, v))
            for q, v, a in zip(reference.q, reference.v, reference.a)
        ]
    )


def test_e11_task_pd_leaves_the_inertial_lag(runs):
    # E11 compensates gravity, so its offset is the lag of the missing feed-forward: the PD
    # supplies F_d = J⁻ᵀ(M q̈_d + c) through Kp e + Kd ė; quasi-statically on the circle
    # (ω = 0.2 rad/s) |e| ≈ |F_d| / |Kp + iωKd| = |F_d| / 4.08 (mean 0.0218 m over the last 3 s,
    # neglecting Λë and the state's offset from the reference). Measured 0.0178 m: require the
    # steady offset within [0.5, 1.5] of the estimate, and not converging (> 5 mm).
    log, setup = runs["report-e11"]
    window = log.t >= 27
    estimate = np.linalg.norm(inertial_force(setup.reference)[window], axis=1).mean() / abs(
        4 + 0.8j
    )
    steady = task_norm(log)[window].mean()
    assert 0.5 * estimate < steady < 1.5 * estimate
    assert task_norm(log)[-1] > 5e-3


def test_e12_integral_reduces_the_lag(runs):
    # Kp = 16, Kd = 8, Ki = 0.5: the impedance at ω = 0.2 is |16 + i(1.6 − 2.5)| = 16.0, four
    # times E11's, so the lag is smaller (measured 6.3 mm vs 17.8 mm); the slow integral mode
    # (Ki/Kp = 1/32 s⁻¹) is still winding at 30 s, so only require it smaller than E11's /2.
    e11, e12 = task_norm(runs["report-e11"][0]), task_norm(runs["report-e12"][0])
    window = runs["report-e12"][0].t >= 27
    assert e12[window].mean() < 0.5 * e11[window].mean()
    assert e12[-1] < e11[-1]
    integral = runs["report-e12"][1].controller.state["integral"]
    assert np.linalg.norm(integral) > 1e-3  # [m·s]: it has gathered the lag


def test_task_pd_without_gravity_compensation_sags_by_jt_g_over_kp(two_link, two_link_no_g):
    # The same law with a g-free model (g(q) ≡ 0 in τ) on the real arm, holding a fixed point:
    # at rest Jᵀ Kp e = g(q), so the sag is e = J⁻ᵀ(q) g(q) / Kp exactly (≈ 30 N / 2000 N/m
    # = 15 mm here), versus E11's compensated law that holds the point exactly.
    target = np.array([0.4, 0.1])  # the E10–E12 circle's start
    kp, kd = 2000.0, 200.0
    t = time_grid(3.0, 2e-3)
    z, x = np.zeros((len(t), 2)), np.tile(target, (len(t), 1))
    q_goal = np.array([-0.4, 1.2])
    ref = ReferenceArrays(z + q_goal, z, z, x, 0 * x, 0 * x)
    controller = TaskPDGravity(two_link_no_g, TaskSpace(two_link_no_g), kp=kp, kd=kd)
    task = TaskSpace(two_link)
    log = simulate(
        controller,
        Plant(two_link, torque_limit="none"),
        ref,
        t,
        q_goal,
        integrator="report",
        task=task,
    )
    q = log.q[-1]
    assert np.linalg.norm(log.v[-1]) < 1e-8
    sag = np.linalg.solve(rm.jacobian(q).T, rm.gravity(q)) / kp
    e = target - log.x[-1]
    np.testing.assert_allclose(e, sag, rtol=1e-6)
    assert np.linalg.norm(e) > 5e-3
    compensated = TaskPDGravity(two_link, task, kp=kp, kd=kd)
    held = simulate(
        compensated,
        Plant(two_link, torque_limit="none"),
        ref,
        t,
        q_goal,
        integrator="report",
        task=task,
    )
    assert np.linalg.norm(target - held.x[-1]) < 1e-8
