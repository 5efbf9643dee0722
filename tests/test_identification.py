"""Identification: the regressor and base parameters against Pinocchio's dynamics, noise-free
recovery of a UR5 with a payload and friction, the identified URDF against the true plant, the
honesty of σ over 20 noise seeds, the excitation's limits, and scripts/identify.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import stack
from stack.identification.consistent import consistent_parameters
from stack.identification.estimate import derivatives, estimate
from stack.identification.excitation import optimise_excitation
from stack.identification.experiment import measured, record
from stack.identification.pipeline import Options, identify, write_outputs
from stack.identification.regressor import base_parameters, model_parameters, regressor_rows
from stack.sim import Friction, Mismatch, Plant

ROOT = Path(__file__).resolve().parents[1]


def random_states(robot, n, seed=3):
    rng = np.random.default_rng(seed)
    shape = (n, robot.nv)
    return rng.uniform(-2, 2, shape), rng.normal(0, 1, shape), rng.normal(0, 1, shape)


@pytest.mark.parametrize("name", ["two_link", "ur5", "panda"])
def test_the_regressor_times_the_parameters_is_the_inverse_dynamics(name):
    robot = stack.load_robot(name)
    b, c = np.linspace(0.1, 0.5, robot.nv), np.linspace(0.2, 0.6, robot.nv)
    theta = model_parameters(robot.model, b, c)
    q, v, a = random_states(robot, 20)
    W = regressor_rows(robot.model, q, v, a)
    data = robot.model.createData()
    tau = np.concatenate([pin.rnea(robot.model, data, *s) + b * s[1] + c * np.sign(s[1])
                          for s in zip(q, v, a)])
    assert np.allclose(W @ theta, tau, rtol=0, atol=1e-10 * np.abs(tau).max())
    # the base parameters carry the same torques: W θ = W_base β(θ)
    base = base_parameters(robot.model)
    assert np.allclose(W[:, base.columns] @ base.of(theta), tau, rtol=0,
                       atol=1e-9 * np.abs(tau).max())
    assert base.rank < theta.size  # (some parameters never show in the torques)


@pytest.fixture(scope="module")
def ur5_experiment():
    """A UR5 carrying an unknown 1 kg payload, with friction, excited by an optimised series."""
    robot = stack.load_robot("ur5")
    base = base_parameters(robot.model)
    plant = Plant(robot, friction=Friction.make(6, 0.5, 0.3), torque_limit="none",
                  mismatch=Mismatch(1.0, 1.0))
    excitation, info = optimise_excitation(robot, plant.limits, base.columns, maxiter=30)
    truth = base.of(model_parameters(plant.model, plant.friction.b, plant.friction.c))
    return robot, base, plant, excitation, info, record(plant, excitation, 10.0), truth


def test_the_excitation_keeps_the_limits_and_excites_every_base_parameter(ur5_experiment):
    robot, base, plant, excitation, info, rec, _ = ur5_experiment
    s = excitation.sample_many(np.linspace(0, excitation.period, 2000))
    assert np.all(s.value >= plant.limits.q_min + 0.1 - 1e-9)
    assert np.all(s.value <= plant.limits.q_max - 0.1 + 1e-9)
    assert np.all(np.abs(s.derivative) <= plant.limits.v_max + 1e-6)
    assert np.all(np.abs(s.second_derivative) <= 5.0 + 1e-6)
    # the column-scaled base regressor over one period: optimised from its random start
    assert info["feasible"] and info["condition"] < 50
    assert info["condition"] < info["start_condition"] / 10
    # analytic derivatives of the series against finite differences
    h = 1e-6
    for t in (0.3, 4.1, 7.7):
        plus, minus, mid = (excitation.sample_many([t + d]) for d in (h, -h, 0.0))
        assert np.allclose((plus.value - minus.value) / (2 * h), mid.derivative, atol=1e-6)
        assert np.allclose((plus.derivative - minus.derivative) / (2 * h),
                           mid.second_derivative, atol=1e-6)


def test_noise_free_identification_recovers_the_base_parameters_and_the_dynamics(
        ur5_experiment, tmp_path):
    robot, base, plant, _, _, rec, truth = ur5_experiment
    keep, q, v, a, tau = derivatives(rec.t, rec.q, rec.tau, rec.dt, None)
    est = estimate(robot.model, base, q[keep], v[keep], a[keep], tau[keep])
    floor = 1e-3 * np.abs(truth).max()  # relative above a thousandth of the largest
    rel = np.abs(est.beta - truth) / np.maximum(np.abs(truth), floor)
    assert rel.max() < 1e-6, (rel.max(), base.names[int(np.argmax(rel))])
    # physically consistent full parameters, written as a URDF, reproduce the true plant
    fit = consistent_parameters(robot.model, base, est.beta, est.sigma)
    assert fit["base_residual"] < 1e-9
    from stack.identification.urdf_out import identified_urdf

    path = identified_urdf(robot, fit["inertias"], fit["b"], fit["c"], tmp_path / "id.urdf")
    ident = stack.load_robot(path, package_dirs=list(robot.package_dirs))
    assert ident.nv == 6 and list(ident.model.names) == list(robot.model.names)
    for j in range(1, ident.model.njoints):  # every link's inertia is valid
        Y = ident.model.inertias[j]
        eig = np.linalg.eigvalsh(Y.inertia)
        assert Y.mass > 0 and eig.min() > 0 and 2 * eig.max() <= eig.sum() + 1e-12
    d_id, d_true = ident.model.createData(), plant.model.createData()
    for qk, vk, ak in zip(*random_states(robot, 50, seed=11)):
        tau_id = (pin.rnea(ident.model, d_id, qk, vk, ak) + ident.model.damping * vk
                  + ident.model.friction * np.sign(vk))
        tau_true = pin.rnea(plant.model, d_true, qk, vk, ak) + plant.friction.torque(vk)
        assert np.linalg.norm(tau_id - tau_true) <= 1e-6 * np.linalg.norm(tau_true)


def test_sigma_is_honest_over_20_noise_seeds(ur5_experiment):
    """σ_q = 1e-5 rad, σ_τ = 0.5 N·m, filtered at 20 Hz: the true base parameters fall within
    1σ, 2σ, 3σ about as often as a normal law says (68, 95, 99.7 %)."""
    robot, base, _, _, _, rec0, truth = ur5_experiment
    z = []
    for seed in range(20):
        rec = measured(rec0, (1e-5, 0.5), seed)
        keep, q, v, a, tau = derivatives(rec.t, rec.q, rec.tau, rec.dt, 20.0)
        est = estimate(robot.model, base, q[keep], v[keep], a[keep], tau[keep])
        z.append(np.abs(est.beta - truth) / est.sigma)
    z = np.array(z)
    within = [(z < k).mean() for k in (1, 2, 3)]
    assert 0.55 <= within[0] <= 0.85, within
    assert 0.88 <= within[1] <= 0.995, within
    assert within[2] >= 0.98, within


def test_identify_writes_the_outputs_and_beats_the_nominal_model(tmp_path):
    robot = stack.load_robot("two_link")
    plant = Plant(robot, torque_limit="none", mismatch=Mismatch(1.3, 0.5))
    result = identify(robot, plant, Options(duration=6.0, period=6.0, maxiter=5))
    paths = write_outputs(result, tmp_path)
    assert [p.name for p in paths] == ["identified.urdf", "parameters.csv", "report.json",
                                       "torques_heldout.png"]
    report = json.loads((tmp_path / "report.json").read_text())
    rms = report["heldout_torque_rms"]
    assert rms["identified"] < 1e-6 * rms["nominal"]
    assert report["true_base_error"]["max_relative_to_largest"] < 1e-6
    rows = (tmp_path / "parameters.csv").read_text().splitlines()
    assert rows[0] == "name,value,sigma,relative_sigma,true" and len(rows) == 1 + result.base.rank


def run(script, *args, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / script), *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def test_identify_from_an_earlier_runs_log(tmp_path):
    """A torque run of the 2-DOF arm under a 30 % mass error and a 0.5 kg payload: its log
    identifies a model whose held-out torques are far closer than the nominal model's."""
    r = run("track.py", "--space", "joint", "--mismatch", "1.3", "0.5", "--dt", "0.001",
            "--duration", "10", "--out", str(tmp_path / "run"), "--no-plot", "--quiet")
    assert r.returncode == 0, r.stderr
    r = run("identify.py", "--robot", "two_link", "--log", str(tmp_path / "run"), "--out",
            str(tmp_path / "id"), "--no-plot")
    assert r.returncode == 0, r.stderr
    rms = json.loads((tmp_path / "id" / "report.json").read_text())["heldout_torque_rms"]
    assert rms["identified"] < 0.05 * rms["nominal"], rms


@pytest.mark.parametrize("args, message", [
    (["--log", "/nonexistent/run"], "no log.npz"),
    (["--noise", "-1", "0"], "non-negative"),
    (["--duration", "1"], "too short"),
    (["--robot", "nope"], "nope"),
    (["--log", ".", "--noise", "0", "0.1"], "drop them"),
])
def test_bad_input_is_one_line_and_exit_2(args, message, tmp_path):
    r = run("identify.py", *args, "--out", str(tmp_path / "id"))
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_the_ur5_identification_presets(tmp_path, capsys):
    """identify.py --preset ur5-payload: the UR5 with an unknown 1 kg payload and friction
    (a short excitation here); a flag beside it overrides the preset's value, and the report
    says which plant was identified."""
    from stack.cli.identify import main as identify

    assert identify(["--list-presets"]) == 0
    listed = capsys.readouterr().out
    assert "ur5-payload " in listed and "ur5-payload-noisy" in listed
    short = ["--duration", "2", "--maxiter", "3", "--no-plot", "--quiet"]
    assert identify(["--preset", "ur5-payload", *short, "--out", str(tmp_path / "a")]) == 0
    report = json.loads((tmp_path / "a" / "report.json").read_text())
    assert report["robot"] == "ur5" and report["preset"] == "ur5-payload"
    assert report["plant"] == {"mismatch": [1.0, 1.0], "friction": {"b": [0.5] * 6,
                                                                    "c": [0.3] * 6}}
    assert report["true_base_error"]["max_relative_to_largest"] < 1e-6
    assert identify(["--preset", "ur5-payload", "--mismatch", "1", "0.5", *short,
                     "--out", str(tmp_path / "b")]) == 0
    report = json.loads((tmp_path / "b" / "report.json").read_text())
    assert report["plant"]["mismatch"] == [1.0, 0.5]
    assert identify(["--preset", "nope", *short, "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown preset 'nope'; presets: ur5-payload" in err
