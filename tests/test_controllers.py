"""The controller ladder: closed-loop error dynamics against their analytic solutions."""

import numpy as np
import pytest
import report_model as rm

from stack.controllers import LAWS, Reference, make_controller
from stack.controllers.joint import ComputedTorque, PIDGravity
from stack.controllers.task import OperationalSpace
from stack.errors import InvalidArgument
from stack.presets import preset
from stack.reference import ReferenceArrays, sample_reference
from stack.scenario import Scenario, run
from stack.sim import Plant, simulate, time_grid
from stack.task_space import TaskSpace
from stack.trajectories import Circle, report_joint_sine

KP = np.array([4.0, 25.0])  # axis 1: critically damped (ζ = 1); axis 2: ζ = 0.2
KD = np.array([4.0, 2.0])


def linear_error(t, e0, de0, kp=KP, kd=KD):
    """Exact solution of ë + Kd ė + Kp e = 0 per axis: (e, ė) at times t."""
    t = np.asarray(t)[:, None]
    e, de = [], []
    for i in range(len(e0)):
        sigma, disc = kd[i] / 2, kd[i] ** 2 - 4 * kp[i]
        if abs(disc) < 1e-12:  # e = (e0 + (ė0 + σ e0) t) e^{−σt}
            A, B = e0[i], de0[i] + sigma * e0[i]
            x = np.exp(-sigma * t[:, 0])
            e.append((A + B * t[:, 0]) * x)
            de.append((B - sigma * (A + B * t[:, 0])) * x)
        else:  # e = e^{−σt}(e0 cos ωt + (ė0 + σ e0)/ω sin ωt)
            w = np.sqrt(-disc) / 2
            A, B = e0[i], (de0[i] + sigma * e0[i]) / w
            c, s, x = np.cos(w * t[:, 0]), np.sin(w * t[:, 0]), np.exp(-sigma * t[:, 0])
            e.append(x * (A * c + B * s))
            de.append(x * ((w * B - sigma * A) * c - (w * A + sigma * B) * s))
    return np.array(e).T, np.array(de).T


def test_linear_error_helper_solves_the_ode():
    t = np.linspace(0, 3, 3001)
    e, de = linear_error(t, [0.2, -0.1], [0.3, 0.5])
    dde = -KD * de - KP * e
    np.testing.assert_allclose(np.gradient(e, t, axis=0)[1:-1], de[1:-1], atol=5e-5)
    np.testing.assert_allclose(np.gradient(de, t, axis=0)[1:-1], dde[1:-1], atol=5e-4)
    # the brief's closed form for Kp = Kd = 4: e = (e0 + (ė0 + 2e0) t) e^{−2t}
    np.testing.assert_allclose(e[:, 0], (0.2 + (0.3 + 0.4) * t) * np.exp(-2 * t), atol=1e-15)


# ---------------------------------------------------------------- computed torque


def _computed_torque_error(two_link, dt):
    t = time_grid(3.0, dt)
    ref = sample_reference(t, report_joint_sine(), "joint", two_link)
    q0, v0 = ref.q[0] + [0.2, -0.15], ref.v[0] + [0.1, 0.3]
    controller = make_controller("computed-torque", two_link, kp=KP, kd=KD)
    log = simulate(controller, Plant(two_link), ref, t, q0, v0, integrator="report")
    e, _ = linear_error(t, ref.q[0] - q0, ref.v[0] - v0)
    return ref.q - log.q, e


def _richardson_check(run_at, dt, scale):
    """Simulated error vs the analytic one at dt and dt/2.

    The plant applies the commanded joint acceleration held over each step (zero-order hold),
    a lag of dt/2: the deviation from the continuous solution is first order,
    δ(dt) = c(t)·dt + O(dt²). So (i) halving dt halves it, and (ii) the Richardson combination
    2 e(dt/2) − e(dt) equals the analytic solution to O(dt²); ``scale`` is the second-order
    bound (≈ Kp²|e0|·dt²/12, the size of the error's fourth derivative times dt²/12).
    """
    e1, a1 = run_at(dt)
    e2, a2 = run_at(dt / 2)
    np.testing.assert_allclose(a2[::2], a1, atol=1e-15)
    dev1, dev2 = np.abs(e1 - a1).max(), np.abs(e2 - a2).max()
    assert 1.8 < dev1 / dev2 < 2.2, (dev1, dev2)
    residual = np.abs(2 * e2[::2] - e1 - a1).max()
    assert residual < scale
    assert residual < 0.05 * dev1
    return np.abs(e1 - a1).max(axis=0), residual


def test_computed_torque_error_follows_the_linear_ode(two_link):
    # Perfect model ⇒ ë + Kd ė + Kp e = 0 per axis. Measured at dt = 2 ms: deviation 7.9e-4 rad,
    # Richardson residual 3.4e-6 rad; bound Kp²|e0| dt²/12 = 625·0.25·4e-6/12 = 5.2e-5 rad.
    dt = 2e-3
    dev, residual = _richardson_check(
        lambda h: _computed_torque_error(two_link, h), dt, 25.0**2 * 0.25 * dt**2 / 12
    )
    # and the first-order deviation itself is within (dt/2)·max|q⃛ᵢ|·∫|hᵢ| per axis: the ZOH lag
    # acting through the error's impulse response hᵢ (∫|h| = 1/Kp = 0.25 s² critically damped,
    # 0.129 s² at ζ = 0.2; max|q⃛| = 4.5 and 16.9 rad/s³ from the analytic e⃛ and the sine's
    # jerk) = [1.1e-3, 2.2e-3] rad at dt = 2 ms; measured [2.1e-4, 7.9e-4].
    np.testing.assert_array_less(dev, 0.5 * dt * np.array([4.5, 16.9]) * [0.25, 0.129])


def _task_error(robot, q0, dt, kp=KP, kd=KD, **options):
    task = TaskSpace(robot)
    x0 = task.x(q0)
    t = time_grid(3.0, dt)
    s = Circle(x0 + np.array([-0.05, 0.02]), 0.1, 0.5).sample_many(t)
    z = np.zeros((len(t), robot.nv))
    ref = ReferenceArrays(z + robot.home, z, z, s.value, s.derivative, s.second_derivative)
    controller = make_controller("operational-space", robot, task, kp=kp, kd=kd, **options)
    log = simulate(
        controller, Plant(robot), ref, t, q0, np.zeros(robot.nv), integrator="report", task=task
    )
    e, _ = linear_error(t, s.value[0] - x0, s.derivative[0], kp, kd)
    return s.value - log.x, e


@pytest.mark.parametrize(
    "robot_name, q0", [("two_link", [0.3, 1.2]), ("three_link", [0.2, 0.9, 0.7])]
)
def test_operational_space_error_follows_the_linear_ode(request, robot_name, q0):
    # Task error e = x_d − x with gravity on: ë + Kd ė + Kp e = 0 per task axis, e0 = (0.05,
    # 0.02) m off a 0.1 m circle. Measured (dt = 2 ms): deviation 1.1e-4 m (2-link) and 6.7e-4 m
    # (3-link), residual 4.7e-7 and 9.2e-6 m; bound Kp²|e0| dt²/12 = 625·0.054·4e-6/12 = 1.1e-5.
    robot = request.getfixturevalue(robot_name)
    dt = 2e-3
    _richardson_check(
        lambda h: _task_error(robot, np.array(q0), h), dt, 25.0**2 * 0.054 * dt**2 / 12
    )


def test_operational_space_square_jacobian_is_the_reports_law(two_link, two_link_task, rng):
    # τ = M J⁻¹(ẍ_d + Kd ė + Kp e − J̇q̇) + n with the closed forms (report eqs. 16–17)
    kp, kd = np.array([4.0, 9.0]), np.array([3.0, 5.0])
    c = OperationalSpace(two_link, two_link_task, kp=kp, kd=kd)
    c.reset(0.01)
    a1, a2 = rm.A1, rm.A2
    checked = 0
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 2)
        if abs(np.sin(q[1])) < 0.2:
            continue
        v = rng.uniform(-2, 2, 2)
        ref = Reference(
            x=rng.uniform(-0.5, 0.5, 2), dx=rng.uniform(-1, 1, 2), ddx=rng.uniform(-1, 1, 2)
        )
        J = rm.jacobian(q)
        s1, c1 = np.sin(q[0]), np.cos(q[0])
        s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
        w1, w12 = v[0], v[0] + v[1]
        dJv = np.array([-a1 * c1 * w1**2 - a2 * c12 * w12**2, -a1 * s1 * w1**2 - a2 * s12 * w12**2])
        a_x = ref.ddx + kd * (ref.dx - J @ v) + kp * (ref.x - rm.fk(q)) - dJv
        tau = rm.inertia(q) @ np.linalg.solve(J, a_x) + rm.coriolis(q, v) + rm.gravity(q)
        np.testing.assert_allclose(c.compute(0.0, q, v, ref), tau, rtol=0, atol=1e-10)
        checked += 1
    assert checked >= 30  # most draws are away from the singular sin θ2 ≈ 0


# ---------------------------------------------------------------- redundancy


def test_redundant_posture_does_not_touch_the_task(three_link, rng):
    # The posture torque is projected by Nᵀ = I − JᵀJ̄ᵀ: J M⁻¹ Nᵀ = 0, so the task acceleration
    # J q̈ + J̇ q̇ the plant produces is the same for any posture gain (rounding: 1e-12 relative
    # to the joint accelerations, which differ by tens of rad/s²).
    task = TaskSpace(three_link)
    plant = Plant(three_link, torque_limit="none")
    soft = make_controller("operational-space", three_link, task, kp_posture=1.0)
    stiff = make_controller("operational-space", three_link, task, kp_posture=50.0)
    checked = 0
    for _ in range(20):
        q, v = rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 3)
        st = task.state(q, v)
        if np.linalg.svd(st.J, compute_uv=False)[-1] < 0.1:
            continue
        ref = Reference(
            x=st.x + rng.uniform(-0.05, 0.05, 2),
            dx=rng.uniform(-0.2, 0.2, 2),
            ddx=rng.uniform(-0.5, 0.5, 2),
        )
        a_soft = plant.acceleration(q, v, soft.compute(0.0, q, v, ref))
        a_stiff = plant.acceleration(q, v, stiff.compute(0.0, q, v, ref))
        scale = np.abs(a_soft - a_stiff).max()
        assert scale > 0.1  # the postures do differ
        np.testing.assert_allclose(st.J @ a_soft, st.J @ a_stiff, atol=1e-12 * (1 + scale) * 10)
        # and the task acceleration is the commanded one: ẍ = ẍ_d + Kd ė + Kp e
        x_acc = st.J @ a_soft + st.dJ_v
        want = ref.ddx + 4.0 * (ref.dx - st.dx) + 4.0 * (ref.x - st.x)
        np.testing.assert_allclose(x_acc, want, atol=1e-10)
        checked += 1
    assert checked >= 10  # enough draws away from singular configurations


def test_redundant_task_error_independent_of_posture_gain(three_link):
    # In continuous time the task error is exactly the linear ODE's whatever the posture gain
    # (previous test); along a sampled run the posture changes the configuration and so the
    # O(dt) hold error only: the difference between kp_posture = 1 and 50 halves with dt and is
    # < 5e-3 of the task error (measured 8.1e-5 m vs 0.05 m at dt = 10 ms; a posture leaking
    # into the task, e.g. uncompensated null-space gravity, gives ~10 %).
    def diff(dt):
        e1, _ = _task_error(three_link, np.array([0.2, 0.9, 0.7]), dt, kp_posture=1.0)
        e50, _ = _task_error(three_link, np.array([0.2, 0.9, 0.7]), dt, kp_posture=50.0)
        return np.abs(e1 - e50).max(), np.abs(e1).max()

    d1, size = diff(0.01)
    d2, _ = diff(0.005)
    assert d1 < 5e-3 * size
    assert 1.8 < d1 / d2 < 2.2


def test_redundant_arm_tracks_and_posture_converges(three_link):
    # A fixed task target 0.11 m away on the gravity-loaded 3-link arm: the task error decays as
    # ë + 4ė + 4e = 0 (to 1e-8 m by 10 s), and the self-motion settles where the projected
    # posture torque vanishes, Nᵀ M Kp (q_home − q) = 0 ⇔ (I − J̄J)(q_home − q) = 0 (J̄ the
    # dynamically consistent inverse): checked to 1e-6 rad, with v → 0.
    task = TaskSpace(three_link)
    q0 = np.array([0.2, 0.9, 0.7])
    xd = task.x(q0) + np.array([-0.1, 0.05])
    t = time_grid(10.0, 0.01)
    z, z2 = np.zeros((len(t), 3)), np.zeros((len(t), 2))
    ref = ReferenceArrays(z + three_link.home, z, z, z2 + xd, z2, z2)
    controller = make_controller("operational-space", three_link, task, kp_posture=10.0)
    log = simulate(controller, Plant(three_link), ref, t, q0, integrator="report", task=task)
    q = log.q[-1]
    assert np.linalg.norm(xd - log.x[-1]) < 1e-6
    assert np.linalg.norm(log.v[-1]) < 1e-6
    M, J = three_link.mass_matrix(q), task.jacobian(q)
    MinvJt = np.linalg.solve(M, J.T)
    Jbar = MinvJt @ np.linalg.inv(J @ MinvJt)
    posture = three_link.home - q
    assert np.linalg.norm(posture) > 0.1  # the posture cannot reach home itself …
    assert np.linalg.norm((np.eye(3) - Jbar @ J) @ posture) < 1e-6  # … but is at rest


# ---------------------------------------------------------------- kinematic


@pytest.mark.parametrize("slope", [0.0, 0.3])
def test_kinematic_p_error_shrinks_by_one_minus_lambda_dt(two_link, slope):
    # qₖ₊₁ = qₖ + (q̇_d + λ eₖ) dt and, for q_d linear in t, q_d(tₖ₊₁) = q_d(tₖ) + q̇_d dt exactly,
    # so eₖ₊₁ = (1 − λ dt) eₖ: 0.6 per step for λ = 4, dt = 0.1 (E2's numbers).
    dt, lam = 0.1, 4.0
    t = time_grid(3.0, dt)
    qd = np.array([0.4, -0.2]) + slope * np.c_[t, -2 * t]
    vd = np.zeros_like(qd) + slope * np.array([1.0, -2.0])
    ref = ReferenceArrays(qd, vd, np.zeros_like(qd))
    log = simulate(
        make_controller("kinematic-p", two_link, kp=lam),
        Plant(two_link),
        ref,
        t,
        qd[0] - [0.1, -0.05],
        integrator="report",
    )
    e = qd - log.q
    ratio = e[1:11] / e[:10]  # |e| ≥ 0.05·0.6¹⁰ = 3e-4 here: rounding stays < 1e-12
    np.testing.assert_allclose(ratio, 1 - lam * dt, rtol=1e-12)
    k = np.arange(len(t))[:, None]
    np.testing.assert_allclose(e, [0.1, -0.05] * 0.6**k, rtol=0, atol=1e-14)


# ---------------------------------------------------------------- PID and anti-windup


def test_pid_gravity_e7_error_bound():
    # E7: PID + gravity without feed-forward; the uncompensated torque is d = M q̈_d + c(q_d, q̇_d),
    # max |d| = 0.117 N·m on the sine. The loop's impedance |Kp + i(ωKd − Ki/ω)| ≥ Kp = 4, so
    # once the start transient has decayed |e| ≲ max|d|/Kp = 0.029 rad (last 10 %: 0.012).
    log, _ = run(preset("report-e7"))
    t = np.arange(1501) * 0.01
    s = report_joint_sine().sample_many(t)
    d = [
        rm.inertia(q) @ a + rm.coriolis(q, v)
        for q, v, a in zip(s.value, s.derivative, s.second_derivative)
    ]
    bound = np.linalg.norm(d, axis=1).max() / 4.0
    e = np.linalg.norm(log.q_ref - log.q, axis=1)
    assert e[log.t >= 13.5].max() < bound
    assert e[-1] < 1e-2
    assert e[0] == pytest.approx(np.pi / 3 - np.pi / 12 - (np.pi / 3 - np.pi / 4))


def _step_run(anti_windup):
    # g = 0 arm, min-jerk step 0 → 1 rad on both joints in 0.5 s, torque limit 4 N·m: joint 1
    # needs ~10 N·m to follow, so it saturates during the rise and the integral (Ki = 20) winds up.
    scenario = Scenario(
        space="joint",
        controller="pid-gravity",
        trajectory="min-jerk",
        params={"start": [0.0, 0.0], "goal": [1.0, 1.0], "tf": 0.5},
        q0=[0.0, 0.0],
        kp=20.0,
        kd=8.0,
        ki=20.0,
        anti_windup=anti_windup,
        torque_limit=4.0,
        gravity=False,
        duration=6.0,
        dt=0.005,
        integrator="rk4",
    )
    log, setup = run(scenario)
    return log, setup


def test_anti_windup_reduces_overshoot():
    # Without anti-windup the integral gathers ∫e over the saturated rise and can only be
    # unwound by an equal area of negative error: a large overshoot (measured 0.41 rad).
    # Clamping stops that integration (0.20 rad), back-calculation bleeds it off (0.007 rad).
    # Bound: each anti-windup overshoot < 0.6 × the plain one; all settle to < 1e-3 rad.
    overshoot = {}
    for mode in (None, "clamp", "back-calculation"):
        log, setup = _step_run(mode)
        assert log.metrics()["saturated_time"] > 0.3
        assert np.max(np.abs(log.tau)) <= 4.0
        overshoot[mode] = float(np.max(log.q - 1.0))
        assert np.linalg.norm(log.q_ref[-1] - log.q[-1]) < 1e-3
        assert setup.controller.integral.mode == (mode or "none")
    assert overshoot[None] > 0.2
    assert overshoot["clamp"] < 0.6 * overshoot[None]
    assert overshoot["back-calculation"] < 0.6 * overshoot[None]


# ---------------------------------------------------------------- cascade


def _e8_lyapunov(dt, duration):
    log, setup = run(preset("report-e8").replace(dt=dt, duration=duration))
    c, ref = setup.controller, setup.reference
    V = np.array([c.lyapunov(log.q[k], log.v[k], ref.at(k)) for k in range(len(log.t))])
    return log, setup, V


def test_backstepping_lyapunov_decreases():
    # E8 (k1 = k2 = 4): V̇ = −k1|e1|² − k2|e2|² = −2kV exactly, so V = V0 e^{−8t} in continuous
    # time. Sampled with the torque held, V may rise per step only by the reference's hold
    # forcing ~ |x⃛_d| dt² √(2V) (circle jerk 0.3·0.2³ m/s³; + 1e-15 rounding) …
    log, setup, V = _e8_lyapunov(0.01, 6.0)
    dt, jerk = 0.01, 0.3 * 0.2**3
    assert np.all(np.diff(V) <= jerk * dt**2 * np.sqrt(2 * V[:-1]) + 1e-15)
    # … it follows the exponential law up to a first-order hold error (measured: ln V off by
    # 0.245 at 2 s, V having fallen by 7 decades; 0.125 at dt/2) …
    _, _, V_half = _e8_lyapunov(0.005, 2.0)
    dev = []
    for values, h in ((V, 0.01), (V_half, 0.005)):
        t = np.arange(len(values)) * h
        early = t <= 2.0 + 1e-9
        dev.append(np.abs(np.log(values[early] / values[0]) + 8 * t[early]).max())
    assert dev[0] < 0.3
    assert 1.8 < dev[0] / dev[1] < 2.2
    # … and both errors vanish
    assert V[-1] < 1e-10 * V[0]
    assert np.linalg.norm(log.x_ref[-1] - log.x[-1]) < 1e-5  # e1 → 0
    assert setup.controller.last_lyapunov == pytest.approx(V[-1], rel=1e-6, abs=1e-15)


# ---------------------------------------------------------------- feed-forward


def test_feed_forward_drift_is_integration_error():
    # E5: g = 0, started on the sine, τ = M(q_d)q̈_d + n(q_d, q̇_d): in continuous time the arm
    # follows the reference exactly; what drifts is the report scheme's first-order error
    # (Euler velocity update, torque held over the step): drift ∝ dt, ratio 2 per halving.
    drift = []
    for dt in (0.01, 0.005, 0.0025):
        log, _ = run(preset("report-e5").replace(dt=dt))
        drift.append(np.linalg.norm(log.q_ref - log.q, axis=1).max())
    assert 0.005 < drift[0] < 0.05  # measured 0.0228 rad over 30 s
    for coarse, fine in zip(drift, drift[1:]):
        assert 1.9 < coarse / fine < 2.1


# ---------------------------------------------------------------- singular configurations


@pytest.mark.parametrize("q2", [0.0, 1e-9])
@pytest.mark.parametrize("name", sorted(LAWS))
def test_no_controller_blows_up_at_the_stretched_arm(two_link, two_link_task, name, q2):
    # At q2 = 0 the Jacobian loses its radial row; an undamped inverse would give |τ| ~ 1/σ² → ∞
    # (1e18 at q2 = 1e-9). Damped, the torques stay of the size of gravity (≤ 18.6 N·m at the
    # horizontal) plus feedback: bound the URDF's effort limit 100 N·m, and the joint-velocity
    # limit 10 rad/s for the velocity commands.
    controller = make_controller(name, two_link, two_link_task)
    controller.reset(0.01)
    for q1 in (0.0, 0.7, -np.pi / 2):
        q = np.array([q1, q2])
        x = two_link_task.x(q)
        radial = x / np.linalg.norm(x)
        for x_ref in (x, 1.1 * x, 0.95 * x + [0.01, 0.02]):  # on, beyond and inside the reach
            ref = Reference(
                q=q.copy(),
                v=np.array([0.1, 0.1]),
                a=np.array([0.2, 0.1]),
                x=x_ref,
                dx=0.5 * radial,
                ddx=0.5 * radial,
            )
            u = controller.compute(0.0, q, np.array([0.3, -0.2]), ref)
            assert np.all(np.isfinite(u))
            bound = 10.0 if controller.command == "velocity" else 100.0
            if name == "mpc":  # its torque bounds are the effort limit, 100 N·m: it may sit on it
                assert np.abs(u).max() <= bound, (q, x_ref, u)
                continue
            assert np.abs(u).max() < bound, (q, x_ref, u)


# ---------------------------------------------------------------- gains


@pytest.mark.parametrize(
    "bad",
    [
        -1.0,
        0.0,
        [4.0, -1.0],
        [4.0, 4.0, 4.0],
        [[4.0, 1.0], [0.0, 4.0]],
        [[1.0, 2.0], [2.0, 1.0]],
        np.nan,
        [4.0, np.inf],
        "four",
        np.ones((2, 2, 2)),
    ],
)
def test_bad_gains_are_refused(two_link, bad):
    with pytest.raises(InvalidArgument):
        ComputedTorque(two_link, kp=bad)
    with pytest.raises(InvalidArgument):
        make_controller("pid-gravity", two_link, ki=bad)


def test_gain_forms_are_equivalent(two_link, rng):
    forms = [
        ComputedTorque(two_link, kp=9.0, kd=[2.0, 2.0]),
        ComputedTorque(two_link, kp=[9.0, 9.0], kd=2.0),
        ComputedTorque(two_link, kp=9 * np.eye(2), kd=[[2.0, 0.0], [0.0, 2.0]]),
    ]
    for c in forms:
        np.testing.assert_array_equal(c.kp, 9 * np.eye(2))
        np.testing.assert_array_equal(c.kd, 2 * np.eye(2))
    q, v = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
    ref = Reference(q=np.zeros(2), v=np.ones(2), a=np.zeros(2))
    taus = [c.compute(0.0, q, v, ref) for c in forms]
    np.testing.assert_array_equal(taus[0], taus[1])
    np.testing.assert_allclose(taus[0], taus[2], atol=1e-14)
    # a full SPD matrix is kept as given, and logged as a matrix
    K = np.array([[5.0, 1.0], [1.0, 3.0]])
    c = ComputedTorque(two_link, kp=K)
    np.testing.assert_array_equal(c.kp, K)
    assert c.gains["kp"] == K.tolist() and c.gains["kd"] == [4.0, 4.0]


def test_repr_state_and_unused_gains(two_link, two_link_task):
    assert repr(ComputedTorque(two_link)) == "ComputedTorque('two_link', kp=4, kd=4)"
    r = repr(PIDGravity(two_link, kp=[4.0, 9.0]))
    assert r.startswith("PIDGravity('two_link', kp=[4., 9.]") and "ki=4" in r and "kd=4" in r
    assert repr(make_controller("feed-forward", two_link)) == "FeedForward('two_link')"
    # PID laws expose their integral, which reset() clears and compute() advances by e·dt
    for name in ("pid-gravity", "task-pid-gravity", "kinematic-pi"):
        c = make_controller(name, two_link, two_link_task)
        c.reset(0.01)
        assert set(c.state) == {"integral"}
        q = np.array([0.3, 0.5])
        x = two_link_task.x(q)
        ref = Reference(
            q=q + [0.1, -0.2],
            v=np.zeros(2),
            a=np.zeros(2),
            x=x + [0.1, -0.2],
            dx=np.zeros(2),
            ddx=np.zeros(2),
        )
        c.compute(0.0, q, np.zeros(2), ref)
        np.testing.assert_allclose(c.state["integral"], [0.001, -0.002], atol=1e-15)
        c.reset(0.01)
        np.testing.assert_array_equal(c.state["integral"], 0.0)
    assert make_controller("computed-torque", two_link).state == {}
    # a gain a law does not take is refused, naming what it takes
    with pytest.raises(InvalidArgument, match="takes kp, kd; ki given"):
        make_controller("computed-torque", two_link, ki=1.0)
    with pytest.raises(InvalidArgument, match="no gains"):
        make_controller("feed-forward", two_link, kp=1.0)
    with pytest.raises(InvalidArgument):
        make_controller("backstepping", two_link, two_link_task, ki=1.0)
    bs = make_controller("backstepping", two_link, two_link_task, kp=2.0, kd=3.0)
    assert bs.gains == {"k1": [2.0, 2.0], "k2": [3.0, 3.0]}


def test_operational_space_tracks_a_6d_pose_on_ur5():
    # UR5, 6-D pose (m = nv = 6), perfect model, Kp = 100, Kd = 20 (critically damped, time
    # constant 0.1 s): the circle with a fixed orientation is tracked to the zero-order-hold
    # error of dt = 2 ms, well under 0.1 mm and 0.1 mrad, and the orientation error is measured
    # on SO(3) (log₃(R_d Rᵀ)).
    from stack.scenario import Scenario, run

    log, setup = run(Scenario(robot="ur5", task="pose", duration=3.0, dt=0.002,
                              torque_limit="none", q0_offset=0.02))
    assert setup.task.kind == "pose" and log.x.shape[1] == 6
    e = log.task_errors()
    assert np.linalg.norm(e[0]) > 0.02  # it starts off the reference
    assert np.max(np.linalg.norm(e[-250:, :3], axis=1)) < 1e-4
    assert np.max(np.linalg.norm(e[-250:, 3:], axis=1)) < 1e-4
    assert log.metrics()["task"]["final"] < 1e-4


def test_backstepping_gains_have_task_and_joint_sizes(three_link):
    # k1 weighs the task error (m = 2 on the planar 3-link arm), k2 the joint velocity error
    # (nv = 3): each is validated for its own size
    from stack.errors import InvalidArgument

    c = make_controller("backstepping", three_link, kp=[1.0, 2.0], kd=[3.0, 4.0, 5.0])
    np.testing.assert_array_equal(np.diag(c.k1), [1.0, 2.0])
    np.testing.assert_array_equal(np.diag(c.k2), [3.0, 4.0, 5.0])
    with pytest.raises(InvalidArgument, match="gain k1 has 3 values, expected 1 or 2"):
        make_controller("backstepping", three_link, kp=[1.0, 2.0, 3.0])


def test_every_registered_gain_states_its_unit():
    for name, spec in LAWS.items():
        assert set(spec.cls.gain_units) == set(spec.gains), name
