"""URDF joint dynamics in the plant (``--friction urdf``) and friction compensation
(``--compensate-friction``): the values read, the smoothing, and what compensation buys."""

import json
import re

import numpy as np
import pytest

from stack.catalogue import shipped_urdf_dir
from stack.cli.track import main
from stack.controllers import kernels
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
    assert friction == {"b": [0.5, 0.5], "c": [0.3, 0.3], "source": "urdf", "compensated": True}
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
