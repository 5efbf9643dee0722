"""The adaptive law's projection onto physically consistent inertial parameters: consistent
results, never farther from any consistent parameters in the Lyapunov metric, the same on both
backends, and its nonnegative least squares against scipy's."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import nnls as scipy_nnls

import stack
from stack.controllers import kernels
from stack.controllers.adaptive import parameters_of
from stack.controllers.consistency import (
    BASIS,
    LAYER,
    ROUNDS,
    STOP_SHARE,
    TOL,
    ConsistentProjection,
    inconsistency,
    nnls,
    unidentifiable_directions,
)
from stack.identification.regressor import base_parameters, regressor_rows

ARMS = ["two_link", "ur5", "panda"]


def _gammas(p, rng):
    A = rng.standard_normal((p, p))
    return [2.0, A @ A.T / p + 0.01 * np.eye(p)]


def _consistent(theta, rng):
    """Physically consistent parameters near θ: each body scaled, plus a point mass."""
    out = theta.reshape(-1, 10) * rng.uniform(0.5, 1.5, (len(theta) // 10, 1))
    for body in out:
        m, c = rng.uniform(0.0, 0.5), rng.uniform(-0.1, 0.1, 3)
        body += pin.Inertia(m, c, np.zeros((3, 3))).toDynamicParameters()
    return out.ravel()


@pytest.mark.parametrize("arm", ARMS)
def test_it_is_consistent_and_never_farther_from_consistent_parameters(arm):
    """The guarantee the Lyapunov argument needs: for x outside C and any θ* in C,
    ‖y − θ*‖ ≤ ‖x − θ*‖ in the metric Γ'⁻¹, and y in C (every body's λ_min(P) ≥ −TOL ‖P‖)."""
    robot = stack.load_robot(arm)
    theta = parameters_of(robot.model)
    rng = np.random.default_rng(0)
    projection = ConsistentProjection(robot.model, layer=0.0)  # on every step, to TOL
    assert np.all(inconsistency(theta) <= TOL)
    for gamma in _gammas(len(theta), rng):
        projection.set_gamma(gamma)
        G = np.linalg.inv(projection.gamma_metric)
        projected = 0
        # 2 % off the nominal model, then 0.5 % steps from the boundary points reached: more
        # than one step of the law leaves outside C (at 10 % and more some projections take
        # more than ROUNDS; each round is still a projection onto a superset of C, so the
        # distance guarantee holds there too, short of TOL)
        start = theta
        for spread in (0.02, 0.005):
            projection.reset()
            for _ in range(30):
                x = start * (1 + spread * rng.standard_normal(len(theta)))
                y = projection(x)
                start = y if spread == 0.02 and y is not x else start
                if np.all(inconsistency(x) <= TOL):
                    assert y is x
                    continue
                projected += 1
                assert inconsistency(y).max() <= TOL
                for _ in range(5):
                    star = _consistent(theta, rng)
                    before, after = (x - star) @ G @ (x - star), (y - star) @ G @ (y - star)
                    assert after <= before * (1 + 1e-12)
            assert projection.capped == 0
        assert projected > 30


@pytest.mark.parametrize("arm", ARMS)
def test_with_a_layer_it_acts_only_outside_it_and_keeps_the_guarantee(arm):
    """The default layer δ: an estimate within it (every body's λ_min(P) ≥ −δ ‖P‖_F) is left
    as it is, even where inconsistent; one outside it is projected to within δ/10 of C, never
    farther from any consistent θ* in the metric Γ'⁻¹."""
    robot = stack.load_robot(arm)
    theta = parameters_of(robot.model)
    rng = np.random.default_rng(5)
    projection = ConsistentProjection(robot.model)
    assert projection.layer == LAYER and projection.stop == STOP_SHARE * LAYER
    G = np.linalg.inv(projection.gamma_metric)
    kept = projected = 0
    for spread in (0.001, 0.003, 0.01, 0.03):
        for _ in range(40):
            x = theta * (1 + spread * rng.standard_normal(len(theta)))
            y = projection(x)
            if inconsistency(x).max() <= LAYER:
                assert y is x
                kept += inconsistency(x).max() > TOL
                continue
            projected += 1
            assert inconsistency(y).max() <= STOP_SHARE * LAYER
            for _ in range(5):
                star = _consistent(theta, rng)
                assert (y - star) @ G @ (y - star) <= (x - star) @ G @ (x - star) * (1 + 1e-12)
    assert kept > 10 and projected > 10 and projection.active_steps == projected


def test_a_consistent_estimate_is_left_as_it_is():
    robot = stack.load_robot("ur5")
    theta = parameters_of(robot.model)
    projection = ConsistentProjection(robot.model)
    assert projection(theta) is theta
    assert projection.active_steps == 0


@pytest.mark.parametrize("arm", ARMS)
def test_the_metric_frees_only_what_no_torque_depends_on(arm):
    """N spans exactly the parameters no joint torque depends on: Y N = 0 on random states,
    and N has the dimension the base parameters leave (p − rank)."""
    robot = stack.load_robot(arm)
    N = unidentifiable_directions(robot.model)
    rng = np.random.default_rng(2)
    q, v, a = (rng.uniform(-1.0, 1.0, (50, robot.nv)) for _ in range(3))
    Y = regressor_rows(robot.model, q, v, a, friction=False)
    assert np.abs(Y @ N).max() <= 1e-9 * np.abs(Y).max()
    assert np.linalg.matrix_rank(Y) == Y.shape[1] - N.shape[1]
    np.testing.assert_allclose(N.T @ N, np.eye(N.shape[1]), atol=1e-12)


def test_the_nonnegative_least_squares_is_scipys():
    rng = np.random.default_rng(3)
    for _ in range(50):
        m, k = rng.integers(5, 30), rng.integers(1, 12)
        C, d = rng.standard_normal((m, k)), rng.standard_normal(m)
        mu = nnls(C.T @ C, -C.T @ d, np.full(k, 1e-12), 50 * k)
        expected, _ = scipy_nnls(C, d)
        np.testing.assert_allclose(C @ mu, C @ expected, atol=1e-10)
        assert np.all(mu >= 0)


@pytest.mark.skipif(not kernels.NAMES, reason=f"no compiled kernels: {kernels.UNAVAILABLE}")
@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_the_kernel_projects_as_the_python_body(arm):
    """The C++ twin against the Python projection on random estimates (arms whose links are
    not point masses: on those, eigenvectors within a near-degenerate eigenspace, and so the
    cuts, differ between numpy's and Eigen's solvers, and the results in the directions no
    torque depends on; test_adaptive.py compares whole runs there)."""
    from stack.controllers.kernels import _laws

    robot = stack.load_robot(arm)
    theta = parameters_of(robot.model)
    rng = np.random.default_rng(4)
    base = base_parameters(robot.model, friction=False)
    seen = set()
    for layer in (0.0, LAYER):
        projection = ConsistentProjection(robot.model, layer=layer)
        for gamma in _gammas(len(theta), rng):
            projection.set_gamma(gamma)
            params = {"G": projection.gamma_metric, "basis": BASIS, "stop": projection.stop,
                      "rounds": ROUNDS, "layer": projection.layer}
            for spread in (0.05, 0.002):
                for _ in range(15):
                    x = theta * (1 + spread * rng.standard_normal(len(theta)))
                    y = projection(x)
                    z, rounds = _laws.consistent_projection(x, params)
                    seen.add((layer, y is x))
                    if y is x:  # within the layer: left alone by both
                        assert np.array_equal(z, x) and rounds == 0
                        continue
                    # each stops within its stop of C, not always after the same rounds: the
                    # points agree to 1e-6, their identifiable parts (what the torque sees) to
                    # 1e-8
                    assert np.abs(base.of(z) - base.of(y)).max() <= 1e-8 * np.abs(
                        base.of(y)).max()
                    assert np.abs(z - y).max() <= 1e-6 * np.abs(y).max()
                    assert inconsistency(z).max() <= projection.stop and 0 < rounds < ROUNDS
    assert {(0.0, False), (LAYER, True), (LAYER, False)} <= seen
