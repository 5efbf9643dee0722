"""Learning-based computed torque: the plant's spring and ripple, the Gaussian-process residual
(a known function to its noise level, NumPy's prediction against scikit-learn's), the
learning-e6 workflow (nominal → identified → learned) and its bad inputs."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from stack.cli.identify import main as identify
from stack.cli.learn import main as learn
from stack.cli.track import main as track
from stack.errors import InvalidArgument
from stack.learning.data import Samples
from stack.learning.fit import farthest_points, fit_residual
from stack.learning.residual import load_residual
from stack.presets import preset
from stack.scenario import Scenario, build
from stack.sim import JointEffects, Plant
from stack.sweep.grid import apply_point

QUIET = ["--no-plot", "--quiet"]


# ---------------------------------------------------------------- the plant's effects


def test_the_spring_and_ripple_enter_the_plants_dynamics_only(two_link):
    effects = JointEffects.make(2, ([3.0, 1.5], 0.2), (0.5, [4.0, 6.0]))
    q, v, tau = np.array([0.7, -0.4]), np.array([0.3, -0.2]), np.array([1.0, 2.0])
    expected = np.array([0.5 * np.sin(4 * 0.7) - 3.0 * (0.7 - 0.2),
                         0.5 * np.sin(6 * -0.4) - 1.5 * (-0.4 - 0.2)])
    assert np.allclose(effects.torque(q), expected, rtol=0, atol=1e-15)
    data = two_link.model.createData()
    plant = Plant(two_link, effects=effects)
    assert np.allclose(plant.acceleration(q, v, tau),
                       pin.aba(two_link.model, data, q, v, tau + expected), atol=1e-12)
    from stack.sim.plant import Friction

    rough = Plant(two_link, effects=effects, friction=Friction.make(2, 0.5, 0.2),
                  implicit_friction=True)  # (the rigid step of an implicit one feels it too)
    assert np.allclose(rough.rigid_acceleration(q, v, tau),
                       pin.aba(two_link.model, data, q, v, tau + expected), atol=1e-12)
    assert np.allclose(rough.acceleration(q, v, tau), pin.aba(
        two_link.model, data, q, v, tau + expected - 0.5 * v - 0.2 * np.sign(v)), atol=1e-12)
    with pytest.raises(InvalidArgument, match="non-negative"):
        JointEffects.make(2, (-1.0, 0.0))
    with pytest.raises(InvalidArgument, match=r"--torque-ripple A has shape \(3,\)"):
        JointEffects.make(2, None, ([1, 2, 3], 4.0))


def test_the_flags_reach_the_plant_and_the_record_and_sweeps_take_them(tmp_path, capsys):
    out = tmp_path / "run"
    assert track(["--space", "joint", "--duration", "0.5", "--joint-spring", "3,1.5", "0.1",
                  "--torque-ripple", "0.5", "4", "--out", str(out), *QUIET]) == 0
    settings = json.loads((out / "summary.json").read_text())["settings"]
    assert settings["joint_spring"] == {"k": [3.0, 1.5], "q0": [0.1, 0.1]}
    assert settings["torque_ripple"] == {"amplitude": [0.5, 0.5], "harmonic": [4.0, 4.0]}
    base = Scenario(space="joint", torque_ripple=(0.5, 4.0))
    point = apply_point(base, {"spring_k": 2.0, "ripple_amplitude": 0.25}, 7)
    assert point.joint_spring == (2.0, 0.0) and point.torque_ripple == (0.25, 4.0)
    assert build(point).plant.effects.k.tolist() == [2.0, 2.0]
    with pytest.raises(InvalidArgument, match="give --torque-ripple A N for its N"):
        apply_point(Scenario(), {"ripple_amplitude": 0.25}, 0)
    capsys.readouterr()
    assert track(["--preset", "report-e1", "--joint-spring", "1", "0", "--out",
                  str(tmp_path / "k")]) == 2  # a kinematic plant has no joint torques
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "joint spring / torque ripple would have no effect" in err


# ---------------------------------------------------------------- the regression


def _synthetic(noise: float, n: int = 700, seed: int = 0):
    """Inputs in a box (q, v, a of a 2-joint arm) and a residual of q1, q2 and v1 plus
    Gaussian noise of σ ``noise`` [N·m]."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.5, 1.5, (n, 6))

    def f(X):
        return np.stack([np.sin(2 * X[:, 0]) + 0.5 * X[:, 1] ** 2 + 0.3 * X[:, 2],
                         np.cos(X[:, 0] + X[:, 1]) - 0.2 * X[:, 1]], axis=1)

    truth = f(X)
    r = truth + rng.normal(0, noise, truth.shape)
    held = rng.uniform(size=n) < 0.25
    samples = Samples(X, r, np.arange(n) * 1e-2, held, np.zeros(n, dtype=int))
    return samples, truth


META = {"robot": "synthetic", "joints": ["j1", "j2"], "gravity": 0.0, "model_theta": [0.0]}


def test_a_known_residual_is_reproduced_to_its_noise_level():
    noise = 0.05
    samples, truth = _synthetic(noise)
    fit = fit_residual(samples, META, inducing=150)
    held = samples.held_out
    mean, sigma = fit.model.predict(samples.X[held])
    # the prediction's error against the truth is well inside the noise; against the noisy
    # data it is the noise itself, and the fitted noise level is the one put in
    rms_truth = np.sqrt(np.mean((mean - truth[held]) ** 2, axis=0))
    rms_data = np.sqrt(np.mean((mean - samples.r[held]) ** 2, axis=0))
    assert np.all(rms_truth < 0.6 * noise), rms_truth  # measured 0.024, 0.020 N·m
    assert np.all((0.9 * noise < rms_data) & (rms_data < 1.2 * noise)), rms_data  # 0.051, 0.053
    learned_noise = np.sqrt(fit.model.noise_var) * fit.model.y_scale
    assert np.allclose(learned_noise, noise, rtol=0.25), learned_noise  # 0.055, 0.042
    within = np.mean(np.abs(samples.r[held] - mean) <= 2 * sigma)
    assert 0.9 <= within <= 0.99  # a Gaussian's 95.4 % (measured 96.3 %)
    # the inputs the residual does not depend on get long length scales (ARD)
    ell = fit.model.length_scale
    assert ell[0, 0] < 3 and ell[0, 3:].min() > 10 * ell[0, 0] and ell[1, 2:].min() > 10


@pytest.mark.parametrize("noise", [0.05, 1e-4])
def test_numpy_prediction_matches_scikit_learns(noise, tmp_path):
    samples, _ = _synthetic(noise, n=400, seed=1)
    fit = fit_residual(samples, META, inducing=120)
    model = load_residual(fit.model.save(tmp_path / "residual.npz"))  # (through the file)
    X = samples.X[samples.held_out][:40]
    Xs = (X - model.x_mean) / model.x_scale
    mean, std = model.predict(X)
    for j, gp in enumerate(fit.regressors):
        ref_mean, ref_std = gp.predict(Xs, return_std=True)
        assert np.allclose(mean[:, j], ref_mean, rtol=0, atol=1e-9)
        assert np.allclose(std[:, j], ref_std, rtol=0, atol=1e-9)
    for x, m, s in zip(X[:10], mean, std):
        one_mean, one_std = model.predict_one(x)
        assert np.allclose(one_mean, m, rtol=0, atol=1e-9)
        assert np.allclose(model.mean_one(x), m, rtol=0, atol=1e-9)
        assert np.allclose(one_std, s, rtol=0, atol=1e-9)


def test_farthest_points_cover_the_data():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(2000, 3))
    chosen = farthest_points(X, 50)
    assert len(set(chosen.tolist())) == 50
    d = np.sqrt(((X[:, None, :] - X[chosen][None]) ** 2).sum(-1)).min(axis=1)
    # the k-centre bound: greedy covers within twice the best radius, so no point is farther
    # from the set than the set's own closest pair
    pair = np.sqrt(((X[chosen][:, None] - X[chosen][None]) ** 2).sum(-1))
    assert d.max() <= pair[~np.eye(50, dtype=bool)].min() + 1e-12


# ---------------------------------------------------------------- the workflow


def _steady(run_dir) -> float:
    return json.loads((run_dir / "summary.json").read_text())["metrics"]["joint"][
        "steady_state"]


def _workflow(root, *plant):
    """learning-e6 (with ``plant`` flags): nominal computed torque, identification from its
    log, computed torque on the identified model, the residual learned from that run, and
    the learned law; returns the folders."""
    d = {k: root / k for k in ("nominal", "identified", "ct-identified", "residual", "learned")}
    model = ["--model-urdf", str(d["identified"] / "identified.urdf")]
    assert track(["--preset", "learning-e6", *plant, "--out", str(d["nominal"]), *QUIET]) == 0
    assert identify(["--robot", "two_link", "--log", str(d["nominal"]), "--out",
                     str(d["identified"]), *QUIET]) == 0
    assert track(["--preset", "learning-e6", *plant, *model, "--out", str(d["ct-identified"]),
                  *QUIET]) == 0
    assert learn(["--log", str(d["ct-identified"]), "--out", str(d["residual"]),
                  "--quiet"]) == 0
    assert track(["--preset", "learning-e6", *plant, *model, "--controller",
                  "learned-computed-torque", "--residual", str(d["residual"]), "--out",
                  str(d["learned"]), *QUIET]) == 0
    return d


@pytest.fixture(scope="module")
def e6(tmp_path_factory):
    return _workflow(tmp_path_factory.mktemp("learning-e6"))


def test_learning_e6_the_learned_law_beats_both_models(e6):
    nominal, identified, learned = (_steady(e6[k]) for k in ("nominal", "ct-identified",
                                                            "learned"))
    # measured: 0.330, 0.081 and 2.2e-4 rad
    assert learned <= 0.1 * nominal and learned <= 0.5 * identified, (nominal, identified,
                                                                        learned)
    report = json.loads((e6["residual"] / "report.json").read_text())
    assert report["calibration"]["within_2_sigma_all"] >= 0.9
    assert all(a < 0.01 * b for a, b in zip(report["heldout_rms"]["after"],
                                            report["heldout_rms"]["before"]))
    assert (e6["residual"] / "residual_heldout.png").stat().st_size > 1000


def test_the_learned_laws_sigma_is_logged_per_step(e6):
    with np.load(e6["learned"] / "log.npz") as log:
        sigma, r_hat, q_ref = log["residual_sigma"], log["residual_hat"], log["q_ref"]
    assert sigma.shape == r_hat.shape == q_ref.shape and np.all(sigma > 0)
    summary = json.loads((e6["learned"] / "summary.json").read_text())
    assert summary["residual"]["at"] == "reference"
    assert summary["settings"]["residual_at"] == "reference"
    assert np.allclose(summary["residual"]["sigma_max"], sigma.max(axis=0))
    # at the reference the prediction is the residual model's own, step by step
    model = load_residual(e6["residual"])
    setup = build(preset("learning-e6").replace(duration=0.05))
    ref = setup.reference
    for k in (0, 3):
        x = np.concatenate([ref.q[k], ref.v[k], ref.a[k]])
        mean, s = model.predict_one(x)
        assert np.allclose(mean, r_hat[k], atol=1e-12) and np.allclose(s, sigma[k], atol=1e-12)


def test_with_a_rigid_body_mismatch_only_the_learned_law_keeps_up_with_identification(
        tmp_path):
    d = _workflow(tmp_path, "--joint-spring", "0", "0", "--torque-ripple", "0", "0")
    identified, learned = _steady(d["ct-identified"]), _steady(d["learned"])
    assert learned <= 1.5 * identified, (identified, learned)  # measured 1.2e-5, 1.3e-7 rad


def test_the_measured_state_variant_runs_and_tracks(e6, tmp_path):
    out = tmp_path / "measured"
    assert track(["--preset", "learning-e6", "--model-urdf",
                  str(e6["identified"] / "identified.urdf"), "--controller",
                  "learned-computed-torque", "--residual", str(e6["residual"]),
                  "--residual-at", "measured", "--out", str(out), *QUIET]) == 0
    assert _steady(out) <= 0.1 * _steady(e6["nominal"])


# ---------------------------------------------------------------- bad inputs


def _one_line(capsys, *words):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err


def test_bad_logs_are_one_line_and_exit_2(e6, tmp_path, capsys):
    runs = {}
    for name, args in (("ur5", ["--robot", "ur5", "--space", "joint", "--duration", "0.3"]),
                       ("unit", ["--robot", "two_link_unit", "--space", "joint",
                                 "--duration", "2"]),
                       ("kinematic", ["--preset", "report-e1"]),
                       ("short", ["--space", "joint", "--duration", "0.5"]),
                       ("brief", ["--space", "joint", "--duration", "3"])):
        runs[name] = tmp_path / name
        assert track([*args, "--out", str(runs[name]), *QUIET]) == 0
    capsys.readouterr()
    cases = [
        ([str(e6["nominal"]), str(runs["ur5"])], ("has 6 joints; the arm 'two_link' has 2",)),
        ([str(e6["nominal"]), str(runs["unit"])],
         ("is a run of 'two_link_unit', not of 'two_link'",)),
        ([str(runs["kinematic"])], ("is a kinematic run",)),
        ([str(runs["short"])], ("has 51 samples", "at least 100")),
        ([str(runs["brief"])], ("held-out samples", "record longer")),
        ([str(tmp_path / "nothing")], ("no log.npz",)),
    ]
    for logs, words in cases:
        assert learn(["--log", *logs, "--out", str(tmp_path / "out")]) == 2, logs
        _one_line(capsys, *words)
    assert learn(["--log", str(e6["nominal"]), "--inducing", "1", "--out",
                  str(tmp_path / "out")]) == 2
    _one_line(capsys, "--inducing takes a whole number ≥ 2, got 1")
    assert not (tmp_path / "out").exists()


def test_bad_residuals_are_one_line_and_exit_2(e6, tmp_path, capsys):
    def run(*args, preset=("--preset", "learning-e6")):
        return track([*preset, "--duration", "0.1", *args, "--out", str(tmp_path / "o"),
                      *QUIET, "--overwrite"])

    law = ["--controller", "learned-computed-torque"]
    assert run(*law) == 2
    _one_line(capsys, "needs --residual DIR")
    assert run("--robot", "ur5", "--space", "joint", *law, "--residual", str(e6["residual"]),
               preset=()) == 2
    _one_line(capsys, "was learned for arm 'two_link'", "not for 'ur5'")
    assert run(*law, "--residual", str(e6["residual"])) == 2  # learned on the identified model
    _one_line(capsys, "residual of another model of 'two_link'")
    assert run(*law, "--residual", str(tmp_path)) == 2
    _one_line(capsys, "no residual.npz there")
    assert run("--residual", str(e6["residual"])) == 2  # computed torque takes none
    _one_line(capsys, "options of learned-computed-torque")
