"""Collision avoidance in the QP laws (stack.controllers.avoidance, issue 29 point 3): the rows
hold on random states and vanish with no pair near, the witness points' drift against finite
differences, the runs on obstacle-panda-circle kept clear of the sphere (distances recomputed
with coal on its own from the logged q), tracking resumed past it, and the backend's note."""

import numpy as np
import pinocchio as pin
import pytest

from stack.collision.distance import Collision
from stack.collision.obstacles import obstacles_of
from stack.controllers.avoidance import INFLUENCE, XI, Avoidance, distance_bound
from stack.controllers.registry import make_controller
from stack.errors import InvalidArgument
from stack.model.limits import JointLimits, exact_acceleration_bounds
from stack.model.robot import load_robot
from stack.presets import preset
from stack.scenario import build, run
from tests.test_collision import _coal_min_distances

SPHERE = preset("obstacle-panda-circle").obstacles  # the preset's 4 cm sphere
LAWS = ("qp-inverse-dynamics", "qp-computed-torque", "qp-resolved-rate")


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def near_states(panda):
    """States of the arm near the sphere: operational-space control's run of the preset (it
    runs into the sphere) at the steps where its d_min is within the influence distance, with
    a random velocity added; and the reference there."""
    log, setup = run(preset("obstacle-panda-circle"))
    d = log.extra["d_min"]
    margin = setup.plant.collision.margin
    steps = np.flatnonzero((d > margin) & (d < margin + INFLUENCE))
    rng = np.random.default_rng(7)
    chosen = rng.choice(steps, 150, replace=False)
    return [(float(log.t[k]), log.q[k], log.v[k] + rng.normal(0, 0.5, panda.nv),
             setup.reference.at(int(k))) for k in chosen]


def _pair(name, robot, collision, dt):
    """(the law with collision rows, the same law without), reset for period dt."""
    gains = {"kp": 4.0} if name == "qp-resolved-rate" else {"kp": 100.0, "kd": 20.0}
    laws = [make_controller(name, robot, None, backend="python", collision=c, **gains)
            for c in (collision.copy(), None)]
    for law in laws:
        law.reset(dt)
    return laws


@pytest.mark.parametrize("name", LAWS)
def test_the_qp_solution_keeps_the_rows_and_equals_the_free_law_with_none(name, panda,
                                                                          near_states):
    """On states near the sphere the solution satisfies every collision row (checked on an
    Avoidance of its own at the same state), where the free law's command breaks one on some
    of them; with the sphere moved 1 m away (no pair within d_i) the two laws agree to 1e-9."""
    dt = 0.01
    collision = Collision(panda, obstacles_of(SPHERE))
    law, free = _pair(name, panda, collision, dt)
    check = Avoidance(collision.copy())
    broken, worst, kept = 0, np.inf, 0
    for t, q, v, ref in near_states:
        command, free_command = law.compute(t, q, v, ref), free.compute(t, q, v, ref)
        if law.diagnostics()["qp_status"][-1] not in (0, 1):
            continue  # relaxed (the rows and the limits in conflict): no row is promised
        kept += 1
        if name == "qp-resolved-rate":
            C, lower = check.velocity_rows(q)
            x, x_free = command, free_command
        else:
            C, lower = check.acceleration_rows(q, v, dt)
            M = pin.crba(panda.model, panda.model.createData(), q)
            M = np.triu(M) + np.triu(M, 1).T
            n = pin.nonLinearEffects(panda.model, panda.model.createData(), q, v)
            x, x_free = np.linalg.solve(M, command - n), np.linalg.solve(M, free_command - n)
        scale = np.abs(lower).max() + 1.0
        worst = min(worst, float(((C @ x - lower) / scale).min()))
        broken += int((C @ x_free - lower).min() < -1e-6 * scale)
    assert kept >= 0.9 * len(near_states), kept
    assert worst > -1e-9, worst
    assert broken >= 10, broken  # the rows bind: without them the command breaks one
    # the sphere 1 m away: no row, the law is the free law
    far = Collision(panda, obstacles_of(["sphere:1.3069,0.1,0.367,0.04"]))
    law, free = _pair(name, panda, far, dt)
    for t, q, v, ref in near_states[:10]:
        assert np.abs(law.compute(t, q, v, ref) - free.compute(t, q, v, ref)).max() < 1e-9
    assert not any(law.avoidance.counts)


def test_the_velocity_damper_row_is_its_formula(panda, near_states):
    """The damper's right side is −ξ (d − d_s)/(d_i − d_s) of coal's distances at q, and its
    rows are the distances' Jacobian (ḋ = J_d v, central differences)."""
    collision = Collision(panda, obstacles_of(SPHERE))
    check = Avoidance(collision.copy())
    for _, q, v, _ in near_states[:5]:
        C, lower = check.velocity_rows(q)
        d = collision.distances(q)
        near = d < collision.margin + INFLUENCE
        assert lower == pytest.approx(-XI * (d[near] - 0.01) / INFLUENCE, abs=1e-12)
        h = 1e-6
        fd = (collision.distances(q + h * v) - collision.distances(q - h * v)) / (2 * h)
        assert C @ v == pytest.approx(fd[near], abs=1e-6)


def test_the_distance_bound_is_the_joint_limits_bound_of_a_distance():
    """d̈_lo is exact_acceleration_bounds' lower bound for a "joint" d with the lower limit
    d_s and a_max = a_b (the limits' own tests hold that bound to the period's motion); and
    from rest at d_s + 1 cm the braking term lets the pair close at most to sqrt(2 a_b 1 cm)."""
    rng = np.random.default_rng(3)
    m = 2000
    d, d_dot = rng.uniform(-0.01, 0.1, m), rng.uniform(-1.0, 1.0, m)
    limits = JointLimits(np.full(m, 0.01), np.full(m, np.inf), np.full(m, np.inf),
                         np.full(m, np.inf), np.full(m, 1.0))
    lo, hi = exact_acceleration_bounds(d, d_dot, 0.01, limits)
    assert np.all(hi == np.inf)
    assert distance_bound(d, d_dot, 0.01, 0.01, 1.0) == pytest.approx(lo, rel=1e-12, abs=1e-9)
    # closing from rest at 2 cm (1 cm above d_s) at the bound's acceleration, the approach speed
    # never exceeds sqrt(2 a_b (d − d_s)) and d stays above d_s
    x, s, dt = np.array([0.02]), np.array([0.0]), 0.01
    for _ in range(500):
        a = distance_bound(x, s, dt, 0.01, 1.0)
        x, s = x + dt * s + 0.5 * dt * dt * a, s + dt * a
        assert x[0] >= 0.01 - 1e-12 and -s[0] <= np.sqrt(2 * 1.0 * (x[0] - 0.01)) + 1e-9
    assert x[0] < 0.0101  # it does close on d_s


def test_the_witness_points_drift_is_their_acceleration_at_zero_joint_acceleration(panda,
                                                                                    near_states):
    """J̇_d v = n · (p̈_b − p̈_a) at a = 0 for the witness points fixed on their bodies: against
    the second central difference of those points along q(t) = q + t v (a = 0), to 1e-6 m/s²."""
    collision = Collision(panda, obstacles_of(SPHERE), self_collision=True)
    avoidance = Avoidance(collision)
    model, data = panda.model, panda.model.createData()
    worst, rows = 0.0, 0
    for _, q, v, _ in near_states[:10]:
        r = collision.rows(q, 0.2)
        pa, pb = collision.witnesses(r.index)
        drift = avoidance.drift(q, v, r.index, r.n)
        pin.forwardKinematics(model, data, q)
        joints = [[collision.joints[k][s] for k in r.index.tolist()] for s in (0, 1)]
        local = [[None if j == 0 else data.oMi[j].actInv(p) for j, p in zip(joints[s], P)]
                 for s, P in ((0, pa), (1, pb))]
        h = 1e-4
        points = []
        for step in (-h, 0.0, h):
            pin.forwardKinematics(model, data, pin.integrate(model, q, step * v))
            points.append([[P[i] if j == 0 else data.oMi[j].act(local[s][i])
                            for i, j in enumerate(joints[s])]
                           for s, P in ((0, pa), (1, pb))])
        acc = [(np.array(points[2][s]) - 2 * np.array(points[1][s]) + np.array(points[0][s]))
               / h**2 for s in (0, 1)]
        expected = np.einsum("mi,mi->m", r.n, acc[1] - acc[0])
        worst = max(worst, float(np.abs(expected - drift).max()))
        rows += len(r.d)
    assert rows > 20 and worst < 1e-6, (rows, worst)


def _free_rms(log, setup, clearance: float, settle: float) -> tuple[float, np.ndarray]:
    """The task RMS [m] over the free part: the steps where the arm at the reference's joints
    q_ref(t) is farther than ``clearance`` [m] from the obstacle, and has been for ``settle``
    [s] (the arm back on the reference)."""
    c = setup.plant.collision
    obstacle = [k for k, (_, b) in enumerate(c.names) if b.startswith("sphere")]
    d_ref = np.array([c.distances(q)[obstacle].min() for q in setup.reference.q])
    clear = d_ref > clearance
    free = clear.copy()
    wait = int(round(settle / log.dt))
    for k in np.flatnonzero(~clear):
        free[k: k + wait + 1] = False
    e = np.linalg.norm(log.x_ref - log.x, axis=1)
    return float(np.sqrt(np.mean(e[free] ** 2))), free


@pytest.mark.parametrize("name,preset_name", [("qp-inverse-dynamics", "obstacle-panda-circle"),
                                               ("qp-resolved-rate", "obstacle-panda-circle"),
                                               ("qp-inverse-dynamics", "obstacle-2dof")])
def test_the_qp_laws_keep_clear_of_the_sphere_and_track_past_it(name, preset_name):
    """obstacle-panda-circle (and obstacle-2dof): the minimum distance, recomputed with coal on
    its own from the logged q at every step, stays ≥ the margin − 1 mm (operational space
    penetrates 39.5 mm and 79.8 mm, test_collision); over the free part the task RMS is ≤ 1.5×
    the same run without the obstacle; a torque law with a kernel runs it, rows included
    (qp-resolved-rate, which has none, its Python body with the rows compiled)."""
    scenario = preset(preset_name).replace(controller=name)
    log, setup = run(scenario)
    settings = setup.settings["collision"]
    names = [tuple(p) for p in settings["pair_names"]]
    d = _coal_min_distances(setup.robot, log.q, settings["obstacles"], names)
    margin = settings["margin"]
    assert d.min() >= margin - 1e-3, (d.min(), log.t[np.argmin(d)])
    assert log.metrics()["collision"]["penetration"] is None
    rows = setup.controller.row_counts()
    assert np.count_nonzero(rows) > 300  # the rows were there, and held
    free_log, free_setup = run(scenario.replace(obstacles=()))
    rms, free = _free_rms(log, setup, margin + INFLUENCE + 0.02, 1.0)
    e = np.linalg.norm(free_log.x_ref - free_log.x, axis=1)
    rms_free = float(np.sqrt(np.mean(e[free] ** 2)))
    assert free.mean() > 0.3  # the free part: a third of the run or more,
    assert free[log.t > log.t[np.argmin(d)]].mean() > 0.3  # much of it past the obstacle
    assert rms <= 1.5 * rms_free, (rms, rms_free)
    if name == "qp-inverse-dynamics":  # a law with a kernel: the kernel runs, rows and all
        assert setup.controller.backend == "compiled" and not setup.controller.compiled_parts


def test_the_compiled_backend_takes_the_torque_laws_rows_and_other_laws_are_unchanged():
    scenario = preset("obstacle-panda-circle").replace(duration=0.05)
    law = build(scenario.replace(controller="qp-inverse-dynamics", backend="compiled")).controller
    assert law.backend == "compiled" and law.avoidance is not None
    with pytest.raises(InvalidArgument, match="without a compiled kernel"):  # (none at all)
        build(scenario.replace(controller="qp-resolved-rate", backend="compiled"))
    setup = build(scenario)  # operational space: no rows, the plant reports as before
    assert not hasattr(setup.controller, "avoidance")
    assert setup.settings["backend_note"] is None or "collision" not in \
        setup.settings["backend_note"]
    free = build(scenario.replace(controller="qp-inverse-dynamics", obstacles=()))
    assert free.controller.avoidance is None


@pytest.mark.parametrize("name, floor", [("qp-computed-torque", 1.0),
                                         ("qp-inverse-dynamics", 1.0),
                                         ("qp-resolved-rate", 0.5)])
def test_the_qp_laws_keep_the_folding_arm_off_itself(name, floor):
    """self-collision-panda: computed torque folds the Panda's fingers into its first link
    (32.6 mm, panda_link1_0 into panda_leftfinger_3, test_collision); the QP laws, whose rows
    cover the self pairs as they do obstacles, keep every self pair apart at every step,
    recomputed from the logged q by coal alone: the torque laws ≥ the margin − 1 mm
    (measured: 10.0 and 9.60 mm closest), qp-resolved-rate ≥ half the margin (measured:
    6.50 mm, 1.15 s inside the margin with every QP solved: docs/obstacles.md)."""
    log, setup = run(preset("self-collision-panda").replace(controller=name))
    settings = setup.settings["collision"]
    names = [tuple(p) for p in settings["pair_names"]]
    d = _coal_min_distances(setup.robot, log.q, settings["obstacles"], names)
    margin = settings["margin"]
    assert d.min() >= min(margin - 1e-3, floor * margin), (d.min(), log.t[np.argmin(d)])
    assert log.metrics()["collision"]["penetration"] is None
    assert np.count_nonzero(setup.controller.row_counts()) > 50  # the rows held it
