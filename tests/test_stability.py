"""stack.sweep.stability: the linearised closed loop against closed forms and the simulation.

The controllers validate their gains positive (stack._checks.as_gain), so the zero and
negative gains below are set on a built controller with ``set_gains(..., any_sign=True)``,
which skips that check (the linearisation and the simulation both only run the law).
"""

import itertools

import numpy as np
import pytest

from stack.scenario import Scenario, build
from stack.sim import simulate
from stack.sweep.stability import ClosedLoop, linearise, sample_indices

# a constant reference (a sine of zero amplitude about home): the frozen-time analysis is then
# exact, and computed torque with a perfect model makes the error dynamics ë + Kd ė + Kp e = 0;
# the start is off it in position (0.2 rad) and velocity (0.1 rad/s) to excite every mode
SET_POINT = Scenario(space="joint", controller="computed-torque", trajectory="sine",
                     params={"amplitude": 0.0}, torque_limit="none", duration=8.0,
                     q0_offset=0.2, v0=[0.1, 0.1])
GAINS = list(itertools.product((-0.5, 0.0, 3.0), (-0.5, 0.0, 5.0)))


def with_gains(scenario, kp, kd, **more):
    setup = build(scenario)
    nv = setup.robot.nv
    gains = {"kp": kp, "kd": kd, **more}
    setup.controller.set_gains(any_sign=True, **{k: g * np.eye(nv) for k, g in gains.items()})
    return setup


def analytic_ct(kp, kd, nv):
    return np.block([[np.zeros((nv, nv)), np.eye(nv)], [-kp * np.eye(nv), -kd * np.eye(nv)]])


def sorted_eig(values):
    values = np.asarray(values)
    return values[np.lexsort((np.round(values.imag, 6), np.round(values.real, 6)))]


@pytest.mark.parametrize("kp, kd", GAINS)
def test_computed_torque_verdict_is_kp_and_kd_positive_and_matches_simulation(kp, kd):
    setup = with_gains(SET_POINT, kp, kd)
    nv = setup.robot.nv
    lin = linearise(setup)
    assert lin.state == ("q", "v")
    for A in lin.jacobians:  # the Jacobian itself, every sampled time
        np.testing.assert_allclose(A, analytic_ct(kp, kd, nv), atol=1e-6)
    assert lin.stable == (kp > 0 and kd > 0)

    log = simulate(setup.controller, setup.plant, setup.reference, setup.t, setup.q0,
                   setup.v0, integrator="rk4")
    e = np.linalg.norm(log.q_ref - log.q, axis=1)
    e0 = e[0]
    assert e0 == pytest.approx(0.2 * np.sqrt(nv))
    late = np.inf if log.diverged else e[int(0.8 * len(e)):].max()
    converges = late < 0.05 * e0
    assert converges == lin.stable  # simulated outcome ⇔ linear verdict
    if lin.max_real > 1e-3:  # a strictly unstable pole excited by the offset: the error grows
        assert log.diverged or late > 1.5 * e0
    elif not lin.stable:  # marginal (a zero gain): the error does not decay
        assert late > 0.5 * e0


@pytest.mark.parametrize("kp, kd", [(4.0, 5.0), (9.0, 2.0), (2.0, 0.5), (0.5, 3.0),
                                    (-1.0, 2.0), (3.0, -0.4)])
def test_computed_torque_eigenvalues_are_the_roots_of_the_error_polynomial(kp, kd):
    # the report's sine (time-varying): with a perfect model the error dynamics are still
    # linear and time-invariant, so every sampled time gives the same eigenvalues
    setup = with_gains(Scenario(space="joint", controller="computed-torque", duration=4.0,
                                torque_limit="none"), kp, kd)
    nv = setup.robot.nv
    lin = linearise(setup, samples=5)
    np.testing.assert_allclose(lin.times, [0.0, 1.0, 2.0, 3.0, 4.0])
    expected = sorted_eig(np.repeat(np.roots([1.0, kd, kp]), nv))  # each root nv times
    for ev in lin.eigenvalues:
        np.testing.assert_allclose(sorted_eig(ev), expected, atol=1e-5)
    assert lin.max_real == pytest.approx(max(np.roots([1.0, kd, kp]).real), abs=1e-5)
    assert lin.stable == (kp > 0 and kd > 0)


def test_pid_gravity_includes_the_integral_state():
    # at rest on a set point with a perfect model: M ë + Kd ė + Kp e + Ki ∫e = 0, so
    # z = (q, v, ξ) has A = [[0, I, 0], [−M⁻¹Kp, −M⁻¹Kd, M⁻¹Ki], [−I, 0, 0]] (ξ̇ = e = q_d − q)
    scenario = SET_POINT.replace(controller="pid-gravity", kp=30.0, kd=8.0, ki=5.0)
    setup = build(scenario)
    nv = setup.robot.nv
    lin = linearise(setup, samples=1)
    assert lin.state == ("q", "v", "integral") and lin.jacobians[0].shape == (3 * nv, 3 * nv)
    M = setup.robot.mass_matrix(setup.reference.q[0])
    Minv = np.linalg.inv(M)
    Z, eye = np.zeros((nv, nv)), np.eye(nv)
    A = np.block([[Z, eye, Z], [-30 * Minv, -8 * Minv, 5 * Minv], [-eye, Z, Z]])
    np.testing.assert_allclose(lin.jacobians[0], A, atol=1e-5)
    np.testing.assert_allclose(sorted_eig(lin.eigenvalues[0]),
                               sorted_eig(np.linalg.eigvals(A)), atol=1e-5)
    assert lin.stable
    # a large Ki destabilises it (Routh: Kd·Kp > Ki·M for one joint); the verdict says so
    unstable = linearise(with_gains(scenario, 30.0, 8.0, ki=2000.0), samples=1)
    assert not unstable.stable and unstable.max_real > 0


def test_kinematic_controllers_use_q_as_state():
    base = Scenario(robot="two_link_unit", space="joint", trajectory="report-cubic",
                    gravity=False, duration=8.0, dt=0.1)
    lin = linearise(build(base.replace(controller="kinematic-p", kp=4.0)))
    assert lin.state == ("q",)
    np.testing.assert_allclose(lin.jacobians[0], -4 * np.eye(2), atol=1e-7)
    lin = linearise(build(base.replace(controller="kinematic-pi", kp=4.0, ki=1.0)))
    assert lin.state == ("q", "integral")
    expected = sorted_eig(np.repeat(np.roots([1.0, 4.0, 1.0]), 2))  # s² + Kp s + Ki
    np.testing.assert_allclose(sorted_eig(lin.eigenvalues[0]), expected, atol=1e-6)
    assert lin.stable


def test_the_plant_s_true_model_shows_in_the_eigenvalues():
    # links 3× heavier than the controller believes, no gravity: ë = (a_d + Kd ė + Kp e)/3,
    # so the eigenvalues are the roots of s² + (Kd/3) s + Kp/3 instead of s² + Kd s + Kp
    base = SET_POINT.replace(kp=4.0, kd=5.0, gravity=False)
    perfect = linearise(build(base), samples=1)
    np.testing.assert_allclose(sorted_eig(perfect.eigenvalues[0]),
                               sorted_eig(np.repeat(np.roots([1, 5, 4]), 2)), atol=1e-5)
    heavy = linearise(build(base.replace(mass_scale=3.0)), samples=1)
    np.testing.assert_allclose(sorted_eig(heavy.eigenvalues[0]),
                               sorted_eig(np.repeat(np.roots([1, 5 / 3, 4 / 3]), 2)),
                               atol=1e-5)
    # viscous friction b unknown to the controller, at rest with gravity: ë = −Kp e − Kd ė
    # − M⁻¹ b v, i.e. A = [[0, I], [−Kp, −Kd − b M⁻¹]]
    setup = build(SET_POINT.replace(kp=4.0, kd=5.0, friction=(2.0, 0.0)))
    rubbing = linearise(setup, samples=1)
    Minv = np.linalg.inv(setup.robot.mass_matrix(setup.reference.q[0]))
    eye = np.eye(2)
    A = np.block([[0 * eye, eye], [-4 * eye, -5 * eye - 2.0 * Minv]])
    np.testing.assert_allclose(rubbing.jacobians[0], A, atol=1e-6)
    assert np.max(np.abs(sorted_eig(rubbing.eigenvalues[0])
                         - sorted_eig(perfect.eigenvalues[0]))) > 0.1


def test_controller_state_is_restored():
    setup = build(SET_POINT.replace(controller="pid-gravity", kp=30.0, kd=8.0, ki=5.0))
    ctrl = setup.controller
    ctrl.reset(0.01)
    ctrl.integral.value = np.array([0.3, -0.7])
    before = ctrl.integral.value.copy()
    ClosedLoop(setup).jacobian(3)
    assert ctrl.dt == 0.01
    np.testing.assert_array_equal(ctrl.integral.value, before)


def test_sample_indices():
    assert sample_indices(101, 5).tolist() == [0, 25, 50, 75, 100]
    assert sample_indices(101, 1).tolist() == [0]
    assert sample_indices(3, 5).tolist() == [0, 1, 2]
