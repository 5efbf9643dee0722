"""Adaptive computed torque (Slotine–Li): the regressor against Pinocchio's dynamics, the
error under a model mismatch against computed torque's, and the Lyapunov function."""

import json

import numpy as np
import pinocchio as pin
import pytest

import stack
from stack._pin import mass_matrix
from stack.cli.track import main
from stack.controllers.adaptive import parameters_of
from stack.controllers.registry import make_controller
from stack.scenario import Scenario, build, run, simulate_setup

MISMATCH = {"mass_scale": 1.3, "payload": 0.5}  # the plant 30 % heavier, 0.5 kg unknown payload


@pytest.mark.parametrize("arm", ["two_link", "ur5", "panda"])
def test_the_regressor_is_m_a_plus_c_v_plus_g(arm):
    """Y(q, v, v_r, a_r) θ = M a_r + C(q, v) v_r + g, with C Pinocchio's Coriolis matrix."""
    robot = stack.load_robot(arm)
    c = make_controller("adaptive-computed-torque", robot)
    model, data = robot.model, robot.model.createData()
    theta = parameters_of(model)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = robot.home + rng.uniform(-0.5, 0.5, robot.nv)
        v, v_r, a_r = rng.standard_normal((3, robot.nv))
        expected = (mass_matrix(model, data, q) @ a_r
                    + pin.computeCoriolisMatrix(model, data, q, v) @ v_r
                    + pin.computeGeneralizedGravity(model, data, q))
        got = c.regressor(q, v, v_r, a_r) @ theta
        assert np.max(np.abs(got - expected)) <= 1e-10 * max(1.0, np.abs(expected).max())


def test_the_preset_shows_it():
    from stack.presets import preset

    ad, _ = run(preset("adaptive-e6"))
    ct, _ = run(preset("adaptive-e6").replace(controller="computed-torque", kp=4.0, kd=4.0))
    assert ad.metrics()["joint"]["steady_state"] < 5e-4  # measured 0.38 mrad
    assert ct.metrics()["joint"]["steady_state"] > 1.0  # measured 1.08 rad


def test_under_a_model_mismatch_it_leaves_a_far_smaller_error_than_computed_torque():
    """The report's E6 sine on a plant 30 % heavier with a 0.5 kg payload: computed torque
    (Kp = Kd = 4) sags 1.08 rad; the adaptive law (Λ = 4 1/s, K_D = 10 N·m·s/rad) 0.45 mrad."""
    base = Scenario(space="joint", duration=30.0, **MISMATCH)
    ct, _ = run(base.replace(controller="computed-torque", kp=4.0, kd=4.0))
    ad, setup = run(base.replace(controller="adaptive-computed-torque", kp=4.0, kd=10.0))
    ss_ct = ct.metrics()["joint"]["steady_state"]
    ss_ad = ad.metrics()["joint"]["steady_state"]
    assert ss_ad * 10 < ss_ct
    summary = ad.diagnostics_summary
    # the estimate moved towards the plant's (not to it: a sine does not excite every direction)
    assert summary["relative_error_final"] < summary["relative_error_nominal"]
    assert ad.diagnostics["theta_hat"].shape == (len(ad.t), 20)


def lyapunov(setup, log):
    """V_k = ½ s_kᵀ M(q_k) s_k + ½ θ̃_kᵀ Γ⁻¹ θ̃_k on the plant's (true) model, θ̃ = θ̂ − θ."""
    c = setup.controller
    model = setup.plant.model
    data = model.createData()
    theta_true = parameters_of(model)
    used = np.vstack([c.theta_nominal, log.diagnostics["theta_hat"][:-1]])  # θ̂ of step k
    lam = c.lam[0, 0]
    ref = setup.reference
    V = np.empty(len(log.t))
    for k in range(len(log.t)):
        q, v = log.q[k], log.v[k]
        s = (ref.v[k] - v) + lam * (ref.q[k] - q)
        err = used[k] - theta_true
        V[k] = 0.5 * s @ mass_matrix(model, data, q) @ s + 0.5 * err @ err / c.gamma
    return V


def test_on_ur5_with_its_default_gains_too():
    """UR5 under the same mismatch: computed torque with the arm's tuned gains (Kp = 100,
    Kd = 20) keeps 0.107 rad of steady-state error; the adaptive law with its defaults (Λ = 10
    1/s, K_D = 20 1/s × diag M(q_home)) 0.65 mrad, with the URDF's torque limits in the plant."""
    base = Scenario(robot="ur5", space="joint", duration=30.0, **MISMATCH)
    ct, _ = run(base.replace(controller="computed-torque"))
    ad, setup = run(base.replace(controller="adaptive-computed-torque"))
    assert np.allclose(np.diag(setup.controller.kd),
                       20 * np.diag(mass_matrix(setup.robot.model, setup.robot.model.createData(),
                                                setup.robot.home)))
    assert ad.metrics()["saturated_time"] == 0.0
    assert ad.metrics()["joint"]["steady_state"] * 10 < ct.metrics()["joint"]["steady_state"]


def test_the_lyapunov_function_rises_only_by_the_discretisation_error():
    """V̇ = −sᵀ K_D s ≤ 0 in continuous time; sampled and held, V may rise within a step by an
    amount that vanishes faster than dt² (measured 2e-4, 5e-6, 4e-8 at dt = 10, 5, 2.5 ms)."""
    rises = []
    for dt in (0.01, 0.005, 0.0025):
        setup = build(Scenario(space="joint", controller="adaptive-computed-torque", dt=dt,
                               duration=10.0, kp=4.0, kd=10.0, **MISMATCH))
        log = simulate_setup(setup)
        V = lyapunov(setup, log)
        assert V[-1] < 0.6 * V[0]  # it decreases over the run
        rises.append(np.diff(V).clip(min=0).sum())
    assert rises[0] < 1e-3 * V[0]
    assert rises[0] / rises[1] > 4 and rises[1] / rises[2] > 4  # at least O(dt²)


def test_the_estimate_is_in_the_log_and_the_summary(tmp_path):
    out = tmp_path / "a"
    assert main(["--space", "joint", "--controller", "adaptive-computed-torque", "--kp", "4",
                 "--kd", "10", "--mismatch", "1.3", "0.5", "--duration", "2", "--no-plot",
                 "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    adaptation = summary["adaptation"]
    assert len(adaptation["theta_final"]) == len(adaptation["theta_true"]) == 20
    assert summary["settings"]["gains"] == {"lam": [4.0, 4.0], "kd": [10.0, 10.0]}
    theta_hat = np.load(out / "log.npz")["theta_hat"]
    assert np.array_equal(theta_hat[-1], adaptation["theta_final"])
    masses = theta_hat[:, ::10]
    assert np.all(masses >= 0)  # the projection
