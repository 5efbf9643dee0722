"""Adaptive computed torque (Slotine–Li): the regressor against Pinocchio's dynamics, the
error under a model mismatch against computed torque's, and the Lyapunov function."""

import json

import numpy as np
import pinocchio as pin
import pytest

import stack
from stack.cli.track import main
from stack.controllers import kernels
from stack.controllers.adaptive import parameters_of
from stack.controllers.consistency import LAYER, TOL, inconsistency
from stack.controllers.registry import make_controller
from stack.identification.regressor import base_parameters
from stack.model._pin import mass_matrix
from stack.reference import Reference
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
    assert ad.metrics()["joint"]["steady_state"] < 5e-4  # measured 0.474 mrad
    assert ct.metrics()["joint"]["steady_state"] > 1.0  # measured 1.08 rad


def test_under_a_model_mismatch_it_leaves_a_far_smaller_error_than_computed_torque():
    """The report's E6 sine on a plant 30 % heavier with a 0.5 kg payload: computed torque
    (Kp = Kd = 4) sags 1.08 rad; the adaptive law (Λ = 4 1/s, K_D = 10 N·m·s/rad) 0.54 mrad."""
    base = Scenario(space="joint", duration=30.0, **MISMATCH)
    ct, _ = run(base.replace(controller="computed-torque", kp=4.0, kd=4.0))
    ad, setup = run(base.replace(controller="adaptive-computed-torque", kp=4.0, kd=10.0))
    ss_ct = ct.metrics()["joint"]["steady_state"]
    ss_ad = ad.metrics()["joint"]["steady_state"]
    assert ss_ad * 10 < ss_ct
    summary = ad.diagnostics_summary["base_parameters"]
    # the identifiable part of the estimate moved towards the plant's (not to it: a sine does
    # not excite every direction; the rest of θ̂ goes wherever the projection needs it)
    assert summary["relative_error_final"] < 0.5 * summary["relative_error_nominal"]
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
        V[k] = 0.5 * s @ mass_matrix(model, data, q) @ s + 0.5 * c.lyapunov_weight(err)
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


@pytest.mark.parametrize("gamma", [1.0, "excitation"])
def test_the_lyapunov_function_rises_only_by_the_discretisation_error(gamma):
    """V̇ = −sᵀ K_D s ≤ 0 in continuous time, for any constant SPD Γ, and the projection onto
    consistent parameters never raises V (tested apart); sampled and held, V may rise within
    a step by an amount that vanishes with dt (measured, with the default projection,
    5.9e-4, 2.0e-5, 3.3e-7 at dt = 10, 5, 2.5 ms with Γ = 1 on the E6 sine; projected on
    every step 6.0e-4, 2.1e-5, 3.3e-7; unprojected 2e-4, 5e-6, 4e-8). The
    excitation-shaped Γ (on adaptive-pe's sine, started off it) adapts far faster and needs
    finer steps (3.4e-5, 9.0e-6, 2.1e-6 at dt = 2, 1, 0.5 ms; unprojected 3.4e-5, 7.2e-6,
    6.3e-7)."""
    rises = []
    dts = (0.01, 0.005, 0.0025) if gamma == 1.0 else (0.002, 0.001, 0.0005)
    for dt in dts:
        if gamma == 1.0:
            scenario = Scenario(space="joint", controller="adaptive-computed-torque", dt=dt,
                                duration=10.0, kp=4.0, kd=10.0, **MISMATCH)
        else:
            from stack.presets import preset

            scenario = preset("adaptive-pe").replace(dt=dt, duration=10.0, q0_offset=0.1)
        setup = build(scenario)
        log = simulate_setup(setup)
        V = lyapunov(setup, log)
        # it decreases over the run (with the shaped Γ, V also weighs the directions the
        # reference does not excite, where θ̃ stays: a smaller share decreases)
        assert V[-1] < (0.6 if gamma == 1.0 else 0.9) * V[0]
        rises.append(np.diff(V).clip(min=0).sum())
    assert rises[0] < 3e-3 * V[0]
    assert rises[0] / rises[1] > 3 and rises[1] / rises[2] > 3  # faster than O(dt^1.5)


def test_the_shaped_gain_stays_bounded_on_a_poorly_exciting_reference():
    """The E6 sine (slow, joint 1 over ±π/2 at 0.2 rad/s) excites some directions barely: the
    shaped Γ gives those the smallest gain, not the largest, so at dt = 10 ms the estimate
    stays bounded and V never rises (with the largest, it ran away to 4e4)."""
    setup = build(Scenario(space="joint", controller="adaptive-computed-torque", dt=0.01,
                           duration=10.0, kp=4.0, kd=10.0, gamma="excitation", **MISMATCH))
    log = simulate_setup(setup)
    V = lyapunov(setup, log)
    assert np.diff(V).clip(min=0).sum() <= 1e-6 * V[0] and V[-1] < V[0]
    c = setup.controller
    assert np.abs(log.diagnostics["theta_hat"]).max() < 10 * np.abs(c.theta_nominal).max()


def _base_error(log, setup):
    """‖β(θ̂_k) − β(θ)‖ / ‖β(θ)‖ at every step: the identifiable part of the estimate."""
    from stack.identification.regressor import base_parameters

    c = setup.controller
    base = base_parameters(c.model, friction=False)
    true = base.of(c.true_parameters)
    theta_hat = log.diagnostics["theta_hat"]
    estimates = theta_hat[:, base.columns] + theta_hat[:, base.rest] @ base.K.T
    return np.linalg.norm(estimates - true, axis=1) / np.linalg.norm(true)


def test_with_persistent_excitation_the_estimate_converges_to_the_plant():
    """adaptive-pe: the unknown plant on a two-frequency sine, Γ shaped by the reference's
    excitation. The base parameters' error falls from 33 % to 0.15 % in 60 s (below 1 % over
    the whole last third); with Γ = 1 on the same run it stays above 10 % (the weakest
    excited direction, link 1's inertia beside gravity, adapts 3500× slower than the
    strongest)."""
    from stack.presets import preset

    log, setup = run(preset("adaptive-pe"))
    err = _base_error(log, setup)
    t = log.t
    assert err[0] == pytest.approx(0.3316, abs=1e-4)
    assert err[-1] < 5e-3
    assert err[t >= 40.0].max() < 1e-2
    assert err[(t >= 40.0)].mean() < err[(t >= 20.0) & (t < 40.0)].mean() / 3  # still falling
    summary = log.diagnostics_summary["base_parameters"]
    assert summary["relative_error_final"] == pytest.approx(err[-1], rel=1e-9)
    assert summary["relative_error_nominal"] == pytest.approx(err[0], rel=1e-9)
    flat, setup_flat = run(preset("adaptive-pe").replace(gamma=1.0))
    assert _base_error(flat, setup_flat)[-1] > 0.1


def test_gamma_from_the_command_line(tmp_path, capsys):
    run_ = ["--space", "joint", "--controller", "adaptive-computed-torque", "--duration", "0.5",
            "--no-plot", "--quiet"]
    assert main([*run_, "--gamma", "excitation:0.5", "--out", str(tmp_path / "a")]) == 0
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["settings"]["gamma"] == "excitation:0.5"
    for value, message in (("fast", "--gamma 'fast': give a positive number, 'excitation'"),
                           ("-1", "gamma must be a positive number"),
                           ("excitation:0", "the rate after 'excitation:' must be a positive")):
        assert main([*run_, "--gamma", value, "--out", str(tmp_path / "b")]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and message in err, err
    assert main(["--space", "joint", "--controller", "computed-torque", "--gamma", "2",
                 "--duration", "0.5", "--no-plot", "--quiet", "--out", str(tmp_path / "c")]) == 2
    assert "does not adapt" in capsys.readouterr().err


def test_projection_from_the_command_line(tmp_path, capsys):
    run_ = ["--space", "joint", "--controller", "adaptive-computed-torque", "--duration", "0.5",
            "--no-plot", "--quiet"]
    for kind, layer in (("none", None), ("consistent", 1e-3), ("consistent:0", 1e-8),
                        ("consistent:0.01", 1e-2)):
        out = tmp_path / kind.replace(":", "_")
        assert main([*run_, "--projection", kind, "--out", str(out)]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["settings"]["projection"] == kind
        assert summary["adaptation"]["projection"]["kind"] == kind
        assert summary["adaptation"]["projection"].get("layer") == layer
    assert main([*run_[:2], "--controller", "computed-torque", *run_[4:], "--projection", "none",
                 "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "does not adapt" in err, err
    for value in ("masses", "consistent:", "consistent:x", "consistent:-1", "consistent:1",
                  "consistent:nan", "none:1"):
        assert main([*run_, "--projection", value, "--out", str(tmp_path / "d")]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and repr(value) in err, err
        assert "consistent, consistent:DELTA (0 <= DELTA < 1), none" in err, err
    assert not (tmp_path / "d").exists()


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
    # the projection: every body physically consistent to the layer δ = 1e-3 at every step
    # (it was projected on some of them), where the unprojected estimate is not within the
    # first second; projected on every step (consistent:0), to TOL
    assert max(inconsistency(row).max() for row in theta_hat) <= LAYER
    assert adaptation["projection"]["kind"] == "consistent"
    assert adaptation["projection"]["active_steps"] > 10
    assert adaptation["projection"]["capped_steps"] == 0
    exact, _ = run(Scenario(space="joint", controller="adaptive-computed-torque", kp=4.0,
                            kd=10.0, duration=1.0, projection="consistent:0", **MISMATCH))
    assert max(inconsistency(row).max() for row in exact.diagnostics["theta_hat"]) <= TOL
    free, _ = run(Scenario(space="joint", controller="adaptive-computed-torque", kp=4.0,
                           kd=10.0, duration=1.0, projection="none", **MISMATCH))
    assert max(inconsistency(row).max() for row in free.diagnostics["theta_hat"]) > 1e-3


@pytest.mark.skipif(not kernels.NAMES, reason=f"no compiled kernels: {kernels.UNAVAILABLE}")
@pytest.mark.parametrize(("gamma", "projection"), [(3.0, "consistent:0"),
                                                   ("excitation", "consistent:0"),
                                                   ("excitation", "consistent")])
def test_the_kernel_follows_the_python_body(gamma, projection):
    """The compiled law against its Python body over 5 s of adaptive-pe (Γ set after the
    kernel is built, as the scenario sets it; 3: not the kernel's default 1): the same θ̂
    history and joint trajectory, projected on every step (consistent:0); with the default
    layer, the same to what the layer allows."""
    from stack.presets import preset

    scenario = preset("adaptive-pe").replace(duration=5.0, gamma=gamma, projection=projection)
    fast, setup_fast = run(scenario.replace(backend="compiled"))
    slow, setup_slow = run(scenario.replace(backend="python"))
    assert (setup_fast.controller.backend, setup_slow.controller.backend) == ("compiled",
                                                                              "python")
    th_fast, th_slow = fast.diagnostics["theta_hat"], slow.diagnostics["theta_hat"]
    assert th_fast.shape == th_slow.shape == (len(fast.t), 20)
    # the projection stops within TOL (1e-8 of ‖P‖) of the consistent set, and its cuts lie
    # in near-degenerate eigenspaces of the point-mass links' pseudo-inertias, where numpy's
    # and Eigen's eigensolvers pick different vectors: the two stop at different points. The
    # directions no torque depends on differ by up to 5e-5 (measured), the base parameters by
    # 7e-7 and the joints by 1.4e-8 rad
    # With the layer, the rounds stop within δ/10 = 1e-4 of C, so the points each backend
    # stops at differ by up to that, and a step near the layer's edge is projected on one
    # backend and not the other: measured, 0.42 % in the base parameters, 2.1 % in the rest,
    # 2.7e-6 rad in the joints, 463 projected steps on both.
    exact = projection == "consistent:0"
    base = base_parameters(setup_fast.controller.model, friction=False)
    np.testing.assert_allclose(base.of(th_fast.T).T, base.of(th_slow.T).T, rtol=0,
                               atol=(1e-5 if exact else 2e-2) * np.abs(base.of(th_slow.T)).max())
    np.testing.assert_allclose(th_fast, th_slow, rtol=0,
                               atol=(1e-3 if exact else 1e-1) * np.abs(th_slow).max())
    np.testing.assert_allclose(fast.q, slow.q, rtol=0, atol=1e-7 if exact else 1e-4)
    np.testing.assert_array_equal(setup_fast.controller.theta, th_fast[-1])
    record_fast = setup_fast.controller.projection_record()
    record_slow = setup_slow.controller.projection_record()
    assert abs(record_fast["active_steps"] - record_slow["active_steps"]) <= 0.01 * len(fast.t)
    assert record_fast["active_steps"] > (1000 if exact else 200)
    assert record_fast["capped_steps"] == record_slow["capped_steps"] == 0
    # every step's estimate within the layer on both (the kernel skips a body's factor while a
    # bound on its smallest eigenvalue settles it)
    for theta_hat in (th_fast, th_slow):
        assert max(inconsistency(row).max() for row in theta_hat) <= (TOL if exact else LAYER)


@pytest.mark.skipif(not kernels.NAMES, reason=f"no compiled kernels: {kernels.UNAVAILABLE}")
@pytest.mark.parametrize("arm", ["two_link", "ur5", "panda", "xarm7"])
def test_the_kernels_one_pass_products_are_the_explicit_regressors(arm):
    """The kernel forms neither Y nor Yᵀ: Y θ̂ is rnea's backward pass of the body wrenches
    and Yᵀ s each body's regressor against its velocity under s. One step from random states
    with a random θ̂ (negative and zero masses among its bodies, an indefinite inertia) gives
    the torque and the updated θ̂ of the Python body, which forms Y, to 1e-10."""
    robot = stack.load_robot(arm)
    rng = np.random.default_rng(1)
    for trial in range(5):
        gamma = 2.0 if trial % 2 else np.diag(rng.uniform(0.5, 2.0, 10 * robot.nv))
        laws = [make_controller("adaptive-computed-torque", robot, backend=b, gamma=gamma,
                                projection="none") for b in ("compiled", "python")]
        theta = parameters_of(robot.model) * rng.uniform(-1.0, 2.0, 10 * robot.nv)
        theta[10 * (trial % robot.nv)] = 0.0
        q = robot.home + rng.uniform(-0.5, 0.5, robot.nv)
        v = rng.standard_normal(robot.nv)
        ref = Reference(q + rng.uniform(-0.1, 0.1, robot.nv), *rng.standard_normal((2, robot.nv)))
        out = []
        for law in laws:
            law.reset(1e-3)
            law.theta = theta
            out.append((law.step(0.0, q, v, ref), law.theta.copy()))
        assert laws[0].backend == "compiled"
        (tau_c, th_c), (tau_p, th_p) = out
        assert np.max(np.abs(tau_c - tau_p)) <= 1e-10 * np.abs(tau_p).max()
        assert np.max(np.abs(th_c - th_p)) <= 1e-10 * np.abs(th_p).max()
        assert np.max(np.abs(th_p - theta)) > 1e-6 * np.abs(theta).max()  # it did adapt


def test_an_excitation_gain_from_a_reference_that_excites_nothing_is_refused():
    from stack.controllers.adaptive import excitation_gain
    from stack.errors import InvalidArgument
    from stack.reference import Reference

    robot = stack.load_robot("two_link")
    robot.model.gravity.linear[:] = 0.0
    c = make_controller("adaptive-computed-torque", robot)
    rest = np.tile(robot.home, (10, 1))
    ref = Reference(rest, np.zeros_like(rest), np.zeros_like(rest), None, None, None)
    with pytest.raises(InvalidArgument, match="the reference excites no parameter"):
        excitation_gain(c, ref)
