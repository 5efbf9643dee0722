"""URDF joint dynamics in the plant (``--friction urdf``) and friction compensation
(``--compensate-friction``): the values read, the smoothing, and what compensation buys."""

import json
import re

import numpy as np
import pytest

from stack.cli.track import main
from stack.controllers import kernels
from stack.model.catalogue import shipped_urdf_dir
from stack.scenario import Scenario, run
from stack.sim.plant import SMOOTHING, Friction

SHIPPED = (shipped_urdf_dir() / "two_link.urdf").read_text()


def with_dynamics(tmp_path, damping, friction):
    text = re.sub(r"(<limit [^>]*/>)",
                  rf'\1<dynamics damping="{damping}" friction="{friction}"/>', SHIPPED)
    assert text.count("<dynamics") == 2
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    return str(path)


def joint_rms(urdf, **kw):
    log, setup = run(Scenario(robot=urdf, space="joint", controller="computed-torque",
                              duration=10.0, **kw))
    return log.metrics()["joint"]["rms"], setup


def test_the_plant_takes_the_urdf_s_damping_and_friction(tmp_path):
    urdf = with_dynamics(tmp_path, 0.5, 0.3)
    _, setup = joint_rms(urdf, friction="urdf")
    assert np.array_equal(setup.plant.friction.b, [0.5, 0.5])
    assert np.array_equal(setup.plant.friction.c, [0.3, 0.3])
    assert setup.settings["friction"]["source"] == "urdf"
    # a URDF without <dynamics>: no friction
    _, setup = joint_rms(str(shipped_urdf_dir() / "two_link.urdf"), friction="urdf")
    assert not setup.plant.friction.active


def test_the_compensated_coulomb_term_is_smoothed_only_near_rest():
    f = Friction.make(2, 0.5, 0.3)
    v = np.array([0.5, -2.0])  # 50 and 200 × the smoothing speed: tanh is ±1 to 1e-21
    assert np.allclose(f.model_torque(v), f.torque(v), rtol=0, atol=1e-15)
    assert np.array_equal(f.model_torque(np.zeros(2)), np.zeros(2))
    small = np.array([1e-4, -1e-4])  # a hundredth of the smoothing speed: linear, slope c/v_s
    assert np.allclose(f.model_torque(small), 0.5 * small + 0.3 * small / SMOOTHING, rtol=1e-4)


def test_compensation_removes_what_viscous_friction_costs_computed_torque(tmp_path):
    free, _ = joint_rms(str(shipped_urdf_dir() / "two_link.urdf"))
    urdf = with_dynamics(tmp_path, 0.5, 0.0)
    plain, _ = joint_rms(urdf, friction="urdf")
    compensated, _ = joint_rms(urdf, friction="urdf", compensate_friction=True)
    assert plain > 5 * free  # measured 6.2 mrad, against 0.97 mrad without friction
    # b·v at the start of each step is held over it while v changes: what is left is O(dt)
    assert compensated < 1.05 * free  # measured 0.982 against 0.970 mrad


def test_compensation_with_coulomb_friction(tmp_path):
    urdf = with_dynamics(tmp_path, 0.5, 0.3)
    plain, _ = joint_rms(urdf, friction="urdf")
    compensated, _ = joint_rms(urdf, friction="urdf", compensate_friction=True)
    assert compensated < plain / 10  # measured 38.3 → 1.8 mrad


@pytest.mark.skipif(kernels.EXTENSION is None, reason=str(kernels.UNAVAILABLE))
def test_compensation_is_added_to_a_compiled_body_too(tmp_path):
    urdf = with_dynamics(tmp_path, 0.5, 0.3)
    logs = [run(Scenario(robot=urdf, space="joint", controller="computed-torque", duration=2.0,
                         friction="urdf", compensate_friction=True, backend=b))[0]
            for b in ("compiled", "python")]
    assert np.max(np.abs(logs[0].tau_cmd - logs[1].tau_cmd)) < 1e-9


def test_friction_flags_on_the_command_line(tmp_path, capsys):
    urdf = with_dynamics(tmp_path, 0.5, 0.3)
    run_ = ["--robot", urdf, "--space", "joint", "--duration", "1", "--no-plot", "--quiet"]
    assert main([*run_, "--friction", "urdf", "--compensate-friction", "--out",
                 str(tmp_path / "a")]) == 0
    friction = json.loads((tmp_path / "a" / "summary.json").read_text())["settings"]["friction"]
    assert friction == {"b": [0.5, 0.5], "c": [0.3, 0.3], "source": "urdf",
                        "compensated": "measured", "integration": "explicit"}
    assert main([*run_, "--friction", "1", "2", "3", "--out", str(tmp_path / "b")]) == 2
    assert "--friction takes two values B C" in capsys.readouterr().err
    assert main([*run_, "--controller", "kinematic-p", "--compensate-friction", "--out",
                 str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "--compensate-friction adds a torque" in err and "\n" == err[-1] and err.count("\n") == 1


def test_a_sweep_takes_urdf_friction_but_not_beside_a_friction_grid(tmp_path, capsys):
    from stack.cli.sweep import main as sweep

    urdf = with_dynamics(tmp_path, 0.5, 0.3)
    base = ["--robot", urdf, "--space", "joint", "--duration", "1", "--no-plot", "--quiet",
            "--friction", "urdf"]
    assert sweep([*base, "--grid", "kp=1:4:2", "--grid", "friction_b=0:1:2", "--out",
                  str(tmp_path / "a")]) == 2
    assert "a friction_b or friction_c grid sets the plant's friction: drop --friction urdf" \
        in capsys.readouterr().err
    assert not (tmp_path / "a").exists()
    assert sweep([*base, "--compensate-friction", "--grid", "kp=1:4:2", "--out",
                  str(tmp_path / "b")]) == 0
    spec = json.loads((tmp_path / "b" / "sweep.json").read_text())
    assert spec["identity"]["scenario"]["friction"] == "urdf"
    assert spec["identity"]["scenario"]["compensate_friction"] is True


# ------------------------------------------------------------------ implicit friction
def test_the_implicit_friction_step_is_backward_euler():
    """One joint: the closed form v⁺ = sign(v)·max(m|v| − c dt, 0)/(m + b dt) (a joint whose
    stopping impulse is within c dt sticks). Seven coupled joints: the step's impulse
    f = M (v − v⁺) − dt B v⁺ meets the optimality conditions of the backward-Euler problem,
    |f_i| ≤ c_i dt, and f_i = c_i dt sign(v⁺_i) where the joint moves, on states that stick
    some joints and not others, some joints without Coulomb friction; a stuck joint's
    velocity exactly zero."""
    from stack.sim.friction_step import FrictionStep

    rng = np.random.default_rng(0)
    dt = 1e-3
    for _ in range(200):
        m, b, c = rng.uniform(1e-4, 2.0), rng.uniform(0, 10), rng.uniform(0, 2)
        v = rng.normal(0, 1) * rng.choice([1e-3, 1.0])
        got = FrictionStep(np.array([b]), np.array([c]))(np.array([[m]]), np.array([v]), dt)
        want = np.sign(v) * max(m * abs(v) - c * dt, 0.0) / (m + b * dt)
        assert got[0] == pytest.approx(want, rel=1e-9, abs=1e-12)
    stuck_seen = moving_seen = 0
    for _ in range(100):
        L = rng.normal(size=(7, 7))
        M = L @ L.T * rng.uniform(1e-3, 1) + np.diag(rng.uniform(1e-4, 1e-2, 7))
        b, c = rng.uniform(0, 10, 7), rng.uniform(0, 2, 7)
        c[rng.random(7) < 0.3] = 0.0  # some joints with no Coulomb term (f_i = 0 there)
        v = rng.normal(0, 1, 7) * rng.choice([1e-3, 1e-2, 1.0], 7)
        u = FrictionStep(b, c)(M, v, dt)
        f = M @ (v - u) - dt * b * u
        scale = dt * max(c.max(), 1e-12)
        assert np.all(np.abs(f) <= dt * c + 1e-9 * scale)  # (= 0 where c_i = 0)
        moving = u != 0.0  # a stuck joint's velocity is exactly zero
        assert np.allclose(f[moving], dt * c[moving] * np.sign(u[moving]), rtol=0,
                           atol=1e-9 * scale)
        stuck_seen += int(np.count_nonzero(~moving))
        moving_seen += int(np.count_nonzero(moving))
    assert stuck_seen > 50 and moving_seen > 50


def test_a_joint_below_its_breakaway_torque_sticks():
    """At rest under a torque within its Coulomb friction a joint stays exactly at rest with
    implicit friction; explicit friction (sign(0) = 0) lets it creep. Above it, it moves."""
    from stack.model.robot import load_robot
    from stack.sim.integrators import step_of
    from stack.sim.plant import Plant

    robot = load_robot("two_link")
    robot.model.gravity.linear[:] = 0.0
    friction = Friction.make(2, 0.0, 0.5)
    q0, dt = robot.home.copy(), 1e-3
    for implicit, tau, moves in ((True, [0.4, -0.45], False), (True, [0.6, 0.0], True),
                                 (False, [0.4, -0.45], True)):
        plant = Plant(robot, friction=friction, torque_limit="none", implicit_friction=implicit)
        step = step_of(plant, "semi-implicit")
        q, v = q0.copy(), np.zeros(2)
        for _ in range(500):
            q, v = step(plant, q, v, np.array(tau), dt)
        assert (np.abs(q - q0).max() > 1e-6) == moves, (implicit, tau)
        if not moves:
            assert np.array_equal(q, q0) and np.array_equal(v, np.zeros(2))


def test_implicit_friction_agrees_with_explicit_where_both_are_stable(tmp_path):
    """The 2-DOF arm with damping 0.5 and Coulomb 0.3 (explicit is stable at these steps): the
    two runs differ by an amount that shrinks about linearly with dt (first order)."""
    urdf = with_dynamics(tmp_path, 0.5, 0.3)
    gaps = []
    for dt in (0.002, 0.001):
        base = Scenario(robot=urdf, space="joint", controller="computed-torque", dt=dt,
                        duration=5.0, friction="urdf", integrator="semi-implicit")
        explicit, _ = run(base)
        implicit, _ = run(base.replace(implicit_friction=True))
        gaps.append(np.abs(explicit.q - implicit.q).max())
    assert gaps[1] < 2e-3  # rad
    assert 1.5 < gaps[0] / gaps[1] < 3.0


def test_xarm7_friction_preset_with_and_without_compensation():
    """xArm7's URDF friction: explicit integration diverges within 2 ms at dt = 1 ms; implicit,
    computed torque leaves joints 5-7 stuck for the whole second half (0.41 rad RMS), and so
    does compensation from the measured velocity (zero at rest); compensation from the
    reference's velocity (a feed-forward) brings the RMS to that of the arm without friction
    (2.06 against 1.94 mrad)."""
    from stack.presets import preset

    explicit, _ = run(preset("friction-xarm7").replace(implicit_friction=False,
                                                       integrator="rk4", duration=0.1))
    assert explicit.diverged and explicit.divergence["time"] <= 0.002
    out = {}
    for comp in (False, True, "reference"):
        log, setup = run(preset("friction-xarm7").replace(compensate_friction=comp))
        assert not log.diverged
        late = log.t >= 5.0
        stuck = np.all(log.v[late][:, 4:] == 0.0, axis=0)
        out[comp] = (log.metrics()["joint"]["rms"], stuck)
    free, _ = run(preset("friction-xarm7").replace(friction=(0.0, 0.0), implicit_friction=False))
    free_rms = free.metrics()["joint"]["rms"]
    assert out[False][0] > 0.2 and out[False][1].all()
    assert out[True][0] > 0.2 and out[True][1].all()
    assert out["reference"][0] < 1.2 * free_rms and not out["reference"][1].any()


def test_implicit_friction_flags(tmp_path, capsys):
    run_ = ["--space", "joint", "--duration", "0.2", "--no-plot", "--quiet"]
    assert main([*run_, "--implicit-friction", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--implicit-friction integrates the plant's friction" in err
    assert main([*run_, "--friction", "0.5", "0.3", "--implicit-friction",
                 "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--integrator semi-implicit or report, not rk4" in err
    assert main([*run_, "--friction", "0.5", "0.3", "--implicit-friction", "--integrator",
                 "semi-implicit", "--compensate-friction", "reference",
                 "--out", str(tmp_path / "c")]) == 0
    friction = json.loads((tmp_path / "c" / "summary.json").read_text())["settings"]["friction"]
    assert friction["integration"] == "implicit" and friction["compensated"] == "reference"
    with pytest.raises(SystemExit) as stop:
        main([*run_, "--friction", "0.5", "0.3", "--compensate-friction", "sideways",
              "--out", str(tmp_path / "d")])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "invalid choice: 'sideways'" in err


def test_the_friction_box_qp_where_the_primal_dual_method_cycles():
    """A 3-joint dual (condition 1e5) on which the primal-dual active set method cycles
    between sets (found by a review: about 0.1 % of calls on physical mass matrices): it says
    so, and the primal active set method finds the point meeting the optimality conditions,
    the same as enumerating every active set."""
    import itertools

    from stack.sim.friction_step import _optimal, _primal_dual, _solve_free, box_qp

    H = np.array([[89307.22079076426, -8159.229576824922, -3146.5490009057285],
                  [-8159.229576824922, 996.8633983399909, 275.80525841878034],
                  [-3146.5490009057285, 275.80525841878034, 122.14553510227239]])
    g = np.array([0.03260742957731139, -0.012902918292670542, 0.0036162406885387995])
    hi = np.array([2.6059120622606365e-06, 2.3685502595161266e-06, 1.1760912515022567e-05])
    assert _primal_dual(H, g, hi) is None
    f = box_qp(H, g, hi)
    assert _optimal(H, g, hi, f)
    best = min((_solve_free(H, g, hi, np.array(side)) for side in
                itertools.product((-1, 0, 1), repeat=3)
                if np.all(np.abs(_solve_free(H, g, hi, np.array(side))) <= hi * (1 + 1e-12))),
               key=lambda x: 0.5 * x @ H @ x + g @ x)
    np.testing.assert_allclose(f, best, rtol=0, atol=1e-12 * hi.max())
