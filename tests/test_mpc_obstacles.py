"""The mpc law's collision constraints (stack.controllers.mpc.distance, issue 29 point 3): the
distance residual against coal and finite differences for every pair type, inside a solved
problem at every knot, the pairs chosen, and obstacle-panda-circle kept clear (distances
recomputed with coal on its own from the logged q) with tracking resumed past the sphere."""

import crocoddyl
import numpy as np
import pinocchio as pin
import pytest

from stack.collision.distance import Collision
from stack.collision.obstacles import obstacles_of
from stack.controllers.avoidance import INFLUENCE
from stack.controllers.mpc.distance import FAR, SELECT, constrained_pairs, residual_class
from stack.model.robot import load_robot
from stack.presets import preset
from stack.scenario import build, run
from tests.test_avoidance import _free_rms
from tests.test_collision import OBSTACLES_PANDA, _coal_min_distances, _tight


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def _residual(robot, c, pairs):
    state = crocoddyl.StateMultibody(robot.model)
    residual = residual_class()(state, robot.nv, c.geom, [c.pairs[k] for k in pairs])
    collector = crocoddyl.DataCollectorMultibody(robot.model.createData())
    data = residual.createData(collector)
    for request in data.gdata.distanceRequests:
        request.gjk_tolerance = request.epa_tolerance = 1e-13
    return residual, data, collector.pinocchio


def test_the_residual_is_the_pairs_distance_and_its_derivative(panda):
    """On random configurations, every pair of the Panda against a sphere, a box and a
    capsule, and itself (convex hulls, boxes): r equals Collision's distance to 1e-9 m, and
    R_x v its central difference along random v to 1e-6 m/s."""
    c = _tight(Collision(panda, obstacles_of(OBSTACLES_PANDA)))
    pairs = list(range(c.n_pairs))
    residual, data, pdata = _residual(panda, c, pairs)
    model, rng, h = panda.model, np.random.default_rng(3), 1e-6
    worst_d, worst_J, kinds = 0.0, 0.0, set()
    for _ in range(15):
        q = panda.home + rng.normal(0, 0.3, panda.nv)
        v = rng.normal(size=panda.nv)
        x = np.concatenate([q, np.zeros(panda.nv)])
        pin.computeJointJacobians(model, pdata, q)
        residual.calc(data, x)
        residual.calcDiff(data, x)
        r, Rx = data.r.copy(), data.Rx[:, : panda.nv].copy()
        worst_d = max(worst_d, float(np.abs(r - c.distances(q)).max()))
        ends = []
        for sign in (1.0, -1.0):
            pin.forwardKinematics(model, pdata, q + sign * h * v)
            residual.calc(data, x)
            ends.append(data.r.copy())
        worst_J = max(worst_J, float(np.abs((ends[0] - ends[1]) / (2 * h) - Rx @ v).max()))
    for i, j in c.pairs:
        kinds |= {type(c.geom.geometryObjects[k].geometry).__name__ for k in (i, j)}
    assert worst_d < 1e-9
    assert worst_J < 1e-6
    assert {"Sphere", "Box", "Capsule", "Convex"} <= kinds, kinds
    # one pair alone (a one-row residual) gives that pair's row
    k = c.n_pairs - 1
    single, sdata, spdata = _residual(panda, c, [k])
    pin.computeJointJacobians(model, spdata, q)
    single.calc(sdata, x)
    single.calcDiff(sdata, x)
    assert abs(sdata.r[0] - r[k]) < 1e-12
    assert np.abs(np.ravel(sdata.Rx)[: panda.nv] - Rx[k]).max() < 1e-12


def test_the_pairs_chosen_are_those_the_path_brings_near(panda):
    """constrained_pairs: exactly the pairs whose distance somewhere on the rows is below
    margin + SELECT."""
    c = Collision(panda, obstacles_of(preset("obstacle-panda-circle").obstacles))
    rng = np.random.default_rng(4)
    rows = panda.home + rng.normal(0, 0.2, (20, panda.nv))
    chosen = constrained_pairs(c, rows, c.margin)
    d = np.array([c.distances(q) for q in rows]).min(axis=0)
    assert chosen == np.flatnonzero(d < c.margin + SELECT).tolist()
    assert 0 < len(chosen) < c.n_pairs


@pytest.fixture(scope="module")
def csqp_run():
    scenario = preset("obstacle-panda-circle").replace(controller="mpc", mpc_solver="csqp")
    return scenario, *run(scenario)


def test_inside_the_solved_problem_each_knot_has_its_own_distances(csqp_run):
    """On the last plan (the problem evaluated there), each constrained knot's residual equals
    Collision's distances at that knot's planned q, and its R_x Collision's Jacobian rows for
    the pairs within the margin + FAR (zero for the others): the residual reads the knot's own
    kinematics, running knots and the terminal one, to 1e-9."""
    _, _, setup = csqp_run
    law = setup.controller
    c = setup.plant.collision
    xs, us = list(law.solver.xs), list(law.solver.us)
    law.mpc.problem.calc(xs, us)
    law.mpc.problem.calcDiff(xs, us)
    xs = np.array(xs)
    worst, worst_J, rows = 0.0, 0.0, 0
    for i in range(1, law.horizon + 1):
        data = law.mpc.problem.terminalData if i == law.horizon else \
            law.mpc.problem.runningDatas[i]
        residual = data.differential.constraints.constraints["distance"].residual
        q = xs[i, : setup.robot.nq]
        d, J = c.jacobian(q)
        worst = max(worst, float(np.abs(residual.r - d[law.constrained]).max()))
        near = d[law.constrained] < c.margin + FAR  # the rows the residual fills
        Rx = np.asarray(residual.Rx)[:, : setup.robot.nv]
        expected = np.where(near[:, None], J[law.constrained], 0.0)
        worst_J = max(worst_J, float(np.abs(Rx - expected).max()))
        rows += int(near.sum())
    assert worst < 1e-9
    assert worst_J < 1e-9 and rows > 0  # the knot's own Jacobian (running and terminal)


def test_mpc_keeps_clear_of_the_sphere_and_tracks_past_it(csqp_run):
    """obstacle-panda-circle by mpc (CSQP): the minimum distance, recomputed with coal on its
    own from the logged q, stays ≥ the margin − 1 mm; the plan constrained the hand's and the
    fingers' pairs with the sphere; over the free part the task RMS is ≤ 1.5× the same run
    without the obstacle; no limit is exceeded."""
    scenario, log, setup = csqp_run
    settings = setup.settings["collision"]
    names = [tuple(p) for p in settings["pair_names"]]
    d = _coal_min_distances(setup.robot, log.q, settings["obstacles"], names)
    margin = settings["margin"]
    assert d.min() >= margin - 1e-3, (d.min(), log.t[np.argmin(d)])
    block = setup.controller.diagnostics_summary()["collision"]
    assert ["panda_hand_0", "sphere_1"] in block["plan_constrains"] and block["filter_rows"]
    metrics = log.metrics()
    assert all(v["time_beyond"] == 0.0 for v in metrics["limits"].values())
    free_log, _ = run(scenario.replace(obstacles=()))
    rms, free = _free_rms(log, setup, margin + INFLUENCE + 0.02, 1.0)
    e = np.linalg.norm(free_log.x_ref - free_log.x, axis=1)
    rms_free = float(np.sqrt(np.mean(e[free] ** 2)))
    assert free.mean() > 0.3 and free[log.t > log.t[np.argmin(d)]].mean() > 0.3
    assert rms <= 1.5 * rms_free, (rms, rms_free)


def test_box_fddp_keeps_clear_by_its_filter_alone():
    """With Box-FDDP (no state constraints in its plan) the limit filter's collision rows keep
    the margin − 1 mm, and the plan constrains no pair."""
    scenario = preset("obstacle-panda-circle").replace(controller="mpc", mpc_solver="fddp",
                                                      duration=6.0)
    log, setup = run(scenario)
    settings = setup.settings["collision"]
    d = _coal_min_distances(setup.robot, log.q, settings["obstacles"],
                            [tuple(p) for p in settings["pair_names"]])
    assert d.min() >= settings["margin"] - 1e-3
    assert setup.controller.diagnostics_summary()["collision"]["plan_constrains"] == []
    assert setup.controller.filter.avoidance is not None
    assert build(scenario.replace(obstacles=())).controller.collision is None


def test_the_plan_sees_an_obstacle_moved_in_the_runs_geometry(panda):
    """An obstacle moved in the run's geometry model (an --interactive slider,
    Collision.move_obstacle) is where the plan's distance constraints see it from the next
    solve: every knot's residual equals Collision's distances at the planned q, to 1e-9 m."""
    scenario = preset("obstacle-panda-circle").replace(controller="mpc", mpc_solver="csqp",
                                                      duration=0.05)
    setup = build(scenario)
    law, c = setup.controller, setup.plant.collision
    law.reset(setup.scenario.dt)
    law.compute(0.0, setup.q0, setup.v0, setup.reference.at(0))
    law.collision.move_obstacle(0, [0.35, 0.12, 0.40])  # the law's copy shares the geometry
    law.compute(0.01, setup.q0, setup.v0, setup.reference.at(1))
    xs, us = list(law.solver.xs), list(law.solver.us)
    law.mpc.problem.calc(xs, us)
    worst = 0.0
    for i in range(1, law.horizon):
        r = law.mpc.problem.runningDatas[i].differential.constraints.constraints[
            "distance"].residual.r
        worst = max(worst, float(np.abs(r - c.distances(np.array(xs[i])[:7])[
            law.constrained]).max()))
    assert worst < 1e-9
    assert np.allclose(c.obstacle_positions()[0], [0.35, 0.12, 0.40])
