"""The batched path equals the single-rollout path (to 1e-12), controller by controller."""

import numpy as np
import pytest

from stack.batch import BATCHED, BatchPlant, make_batch_controller, simulate_batch
from stack.controllers import make_controller
from stack.errors import InvalidArgument
from stack.scenario import Scenario, build
from stack.sim import Friction, Plant, simulate

B = 5
KP = np.linspace(2.0, 12.0, B)
KD = np.linspace(3.0, 7.0, B)
KI = np.linspace(0.5, 4.0, B)


@pytest.fixture(scope="module")
def setups():
    base = Scenario(space="joint", duration=2.0, dt=0.01, torque_limit="none")
    # feed-forward runs open loop: with gravity the arm's unstable fall amplifies rounding
    # (e^{λt} ~ 1e4 over 2 s), so it is compared as in the report's E5, with g = 0
    return {"closed": build(base), "open": build(base.replace(gravity=False))}


@pytest.fixture(scope="module")
def setup(setups):
    return setups["closed"]


def _single(setup, name, i, q0, integrator, friction=(0.0, 0.0), limit=None):
    gains = {"feed-forward": {}, "computed-torque": dict(kp=KP[i], kd=KD[i]),
             "pd-gravity": dict(kp=KP[i], kd=KD[i]),
             "pid-gravity": dict(kp=KP[i], kd=KD[i], ki=KI[i])}[name]
    controller = make_controller(name, setup.robot, **gains)
    plant = Plant(setup.robot, friction=Friction.make(2, *friction),
                  torque_limit=limit if limit is not None else "none")
    return simulate(controller, plant, setup.reference, setup.t, q0, integrator=integrator)


@pytest.mark.parametrize("integrator", ["report", "semi-implicit", "rk4"])
@pytest.mark.parametrize("name", BATCHED)
def test_batched_equals_single(setups, name, integrator):
    setup = setups["open" if name == "feed-forward" else "closed"]
    rng = np.random.default_rng(7)
    q0 = setup.q0[:, None] + rng.uniform(-0.3, 0.3, (2, B))
    controller = make_batch_controller(name, setup.robot, B, kp=KP, kd=KD, ki=KI, threads=2)
    plant = BatchPlant(setup.robot.model, B, threads=2)
    batch = simulate_batch(controller, plant, setup.reference, setup.t, q0,
                           integrator=integrator)
    for i in range(B):
        log = _single(setup, name, i, q0[:, i], integrator)
        np.testing.assert_allclose(batch.q[:, :, i], log.q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.v[:, :, i], log.v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.tau[:, :, i], log.tau, rtol=0, atol=1e-10)
        assert batch.joint_rms()[i] == pytest.approx(log.metrics()["joint"]["rms"], abs=1e-12)
    assert np.all(np.isnan(batch.diverged_at))


def test_batched_plant_friction_and_limits_per_rollout(setup):
    b = np.linspace(0.0, 1.0, B)
    c = np.linspace(0.0, 0.3, B)
    limit = np.linspace(3.0, 20.0, B)
    q0 = np.repeat(setup.q0[:, None], B, axis=1)
    controller = make_batch_controller("computed-torque", setup.robot, B, kp=KP, kd=KD)
    plant = BatchPlant(setup.robot.model, B, friction_b=b, friction_c=c, torque_limit=limit)
    batch = simulate_batch(controller, plant, setup.reference, setup.t, q0, integrator="rk4")
    for i in range(B):
        log = _single(setup, "computed-torque", i, q0[:, i], "rk4", (b[i], c[i]), limit[i])
        np.testing.assert_allclose(batch.q[:, :, i], log.q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.tau[:, :, i], log.tau, rtol=0, atol=1e-10)
        assert np.max(np.abs(batch.tau[:, :, i])) <= limit[i]


def test_batched_divergence_is_per_rollout(setup):
    kd = np.array([4.0, 4.0, 1e4, 4.0, 4.0])  # kd·dt = 100: explicit integration blows up
    q0 = np.repeat(setup.q0[:, None], B, axis=1)
    controller = make_batch_controller("computed-torque", setup.robot, B, kp=4.0, kd=kd)
    batch = simulate_batch(controller, BatchPlant(setup.robot.model, B), setup.reference,
                           setup.t, q0, integrator="report")
    assert np.isfinite(batch.diverged_at[2]) and 0 < batch.diverged_at[2] < 1.0
    assert np.all(np.isnan(batch.diverged_at[[0, 1, 3, 4]]))
    assert np.all(np.isfinite(batch.q[:, :, 0]))


def test_the_batched_laws_are_the_registry_s():
    from stack.controllers import LAWS, PDGravity
    from stack.controllers.registry import LawSpec

    # the four joint laws whose Pinocchio work is RNEA, each with its own compute_batch
    assert set(BATCHED) == {"feed-forward", "computed-torque", "pd-gravity", "pid-gravity"}
    assert all(LAWS[name].batched for name in BATCHED)

    class Mine(PDGravity):  # changes compute: PDGravity's batched arithmetic is not its own
        def compute(self, t, q, v, ref):
            return np.zeros(2)

    assert not LawSpec(Mine, "a user's PD", plugin="mine.py:Mine").batched


def test_bad_batched_input(setup):
    with pytest.raises(InvalidArgument, match="no batched form"):
        make_batch_controller("operational-space", setup.robot, B)
    with pytest.raises(InvalidArgument, match=r"shape \(3,\)"):
        make_batch_controller("computed-torque", setup.robot, B, kp=[1.0, 2.0, 3.0])
    with pytest.raises(InvalidArgument, match="positive"):
        make_batch_controller("computed-torque", setup.robot, B, kp=-1.0)
