"""Run logs: the log.csv / summary.json contract and the metrics, against hand computations."""

import json
import math

import numpy as np
import pytest

import stack
from stack.output.log import RunLog, error_metrics, load_csv, settling_time
from stack.presets import preset
from stack.scenario import run


@pytest.fixture(scope="module")
def task_run(tmp_path_factory):
    """E10 (2-DOF, task space, 30 s at 0.01 s) run once and saved."""
    log, setup = run(preset("report-e10"))
    directory = log.save(tmp_path_factory.mktemp("e10"))
    return log, setup, directory


def test_task_csv_header_rows_and_full_precision(task_run):
    log, _, directory = task_run
    header = (directory / "log.csv").read_text().splitlines()[0]
    assert header == ("t,q1,q2,v1,v2,tau1,tau2,tau_cmd1,tau_cmd2,q_ref1,q_ref2,x1,x2,x_ref1,x_ref2")
    table = load_csv(directory / "log.csv")
    # one row per control step: t = 0, 0.01, …, 30 → 3001 rows
    assert len(table["t"]) == 3001 == len(log.t)
    np.testing.assert_allclose(table["t"], np.arange(3001) * 0.01, rtol=0, atol=1e-12)
    # 17 significant digits: every value comes back bit for bit
    for name, array in (
        ("q", log.q),
        ("v", log.v),
        ("tau", log.tau),
        ("tau_cmd", log.tau_cmd),
        ("q_ref", log.q_ref),
        ("x", log.x),
        ("x_ref", log.x_ref),
    ):
        for i in range(array.shape[1]):
            np.testing.assert_array_equal(table[f"{name}{i + 1}"], array[:, i])
    np.testing.assert_array_equal(table["t"], log.t)


def test_npz_round_trip(task_run):
    log, _, directory = task_run
    with np.load(directory / "log.npz") as data:
        for name in ("t", "q", "v", "tau", "tau_cmd", "q_ref", "x", "x_ref"):
            np.testing.assert_array_equal(data[name], getattr(log, name))
        assert float(data["dt"]) == 0.01
        assert json.loads(str(data["settings"]))["controller"] == "operational-space"


def test_summary_json(task_run):
    log, setup, directory = task_run
    summary = json.loads((directory / "summary.json").read_text())
    assert summary["version"] == stack.__version__
    metrics = summary["metrics"]
    for space in ("joint", "task"):
        assert set(metrics[space]) == {"rms", "max", "final", "steady_state"}
    for key in ("settling_time", "effort", "saturated_time", "diverged"):
        assert key in metrics
    assert metrics["diverged"] is False and summary["divergence"] is None
    # the numbers are the log's metrics, recomputed here from the arrays
    e = np.linalg.norm(log.x_ref - log.x, axis=1)
    assert metrics["task"]["rms"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
    assert metrics["task"]["max"] == pytest.approx(e.max(), rel=1e-12)
    assert metrics["task"]["final"] == pytest.approx(e[-1], rel=1e-12)
    assert metrics["task"]["steady_state"] == pytest.approx(e[log.t >= 27.0 - 1e-9].mean())
    # the last row's command (at t_N) is never applied
    assert metrics["effort"] == pytest.approx(np.sum(log.tau[:-1] ** 2) * 0.01, rel=1e-12)
    assert metrics["saturated_time"] == 0.0  # the preset runs without a torque limit
    settings = summary["settings"]
    for key in (
        "robot",
        "controller",
        "gains",
        "integrator",
        "dt",
        "duration",
        "friction",
        "mismatch",
        "initial_state",
    ):
        assert key in settings, key
    assert settings["robot"] == "two_link"
    assert settings["controller"] == "operational-space"
    assert settings["gains"] == {"kp": [4.0, 4.0], "kd": [4.0, 4.0]}
    assert settings["integrator"] == "report" and settings["dt"] == 0.01
    assert settings["duration"] == 30.0
    assert settings["friction"] == {"b": [0.0, 0.0], "c": [0.0, 0.0], "source": "given",
                                    "compensated": False, "integration": "explicit"}
    assert settings["mismatch"] == {"mass_scale": 1.0, "payload": 0.0}
    assert settings["initial_state"]["q0"] == pytest.approx([-np.pi / 4, np.pi / 3])
    assert settings["initial_state"]["v0"] == [0.0, 0.0]


def test_kinematic_log_has_no_torque_and_v_is_the_command(tmp_path):
    log, setup = run(preset("report-e2"))
    log.save(tmp_path)
    header = (tmp_path / "log.csv").read_text().splitlines()[0]
    assert header == "t,q1,q2,v1,v2,q_ref1,q_ref2"
    table = load_csv(tmp_path / "log.csv")
    assert len(table["t"]) == 81  # 8 s at 0.1 s
    # E2's command q̇ = q̇_d + λ(q_d − q), λ = 4, recomputed from the logged q
    command = setup.reference.v + 4.0 * (log.q_ref - log.q)
    np.testing.assert_allclose(log.v, command, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(np.c_[table["v1"], table["v2"]], log.v)
    m = log.metrics()
    assert m["effort"] == 0.0 and m["saturated_time"] == 0.0 and "task" not in m


# ---------------------------------------------------------------- metrics by hand


def synthetic_log():
    """11 rows, dt = 0.5 s: joint error e_k = s_k·[3, 4] (|e_k| = 5 s_k), a known torque."""
    dt = 0.5
    t = np.arange(11) * dt
    s = np.array([1.0, 0.01, 0.5, 0.3, 0.1, 0.05, 0.019, 0.01, 0.005, 0.002, 0.001])
    q_ref = np.tile([0.2, -0.1], (11, 1))
    q = q_ref - s[:, None] * [3.0, 4.0]
    tau = np.zeros((11, 2))
    tau[:, 0] = np.arange(11)  # Σ τᵀτ over the 10 held rows (not the last) = Σ_{k<10} k² = 285
    tau[3, 1] = 2.0  # + 4
    tau_cmd = tau.copy()
    tau_cmd[[2, 3, 7], 1] = 12.0  # three rows over a 10 N·m limit
    log = RunLog(
        t=t,
        q=q,
        v=np.zeros((11, 2)),
        q_ref=q_ref,
        tau=tau,
        tau_cmd=tau_cmd,
        dt=dt,
        torque_limit=np.array([100.0, 10.0]),
    )
    return log, 5 * s


def test_metrics_against_hand_computation():
    log, norm = synthetic_log()
    m = log.metrics()
    j = m["joint"]
    assert j["rms"] == pytest.approx(math.sqrt(np.sum(norm**2) / 11), rel=1e-14)
    assert j["max"] == pytest.approx(5.0, rel=1e-14)
    assert j["final"] == pytest.approx(0.005, rel=1e-12)
    # last 10 % of the run: t ≥ 0.9 × 5 s = 4.5 s → rows 9 and 10
    assert j["steady_state"] == pytest.approx((0.010 + 0.005) / 2, rel=1e-12)
    # 2 % band of the max 5 → 0.1. Outside it: rows 0, 2, 3, 4, 5 (row 1 dips in and leaves
    # again); settled from row 6 on → 3.0 s
    assert m["settling_time"] == pytest.approx(3.0)
    assert m["effort"] == pytest.approx((285 + 4) * 0.5, rel=1e-14)
    assert m["saturated_time"] == pytest.approx(3 * 0.5)
    assert m["diverged"] is False


def test_task_metrics_use_the_task_error():
    log, _ = synthetic_log()
    # a task error that settles later than the joint one: |x_ref − x| = 1 until row 8
    log.x_ref = np.zeros((11, 2))
    log.x = np.zeros((11, 2))
    log.x[:9, 1] = 1.0
    m = log.metrics()
    assert m["task"] == {
        "rms": pytest.approx(math.sqrt(9 / 11)),
        "max": 1.0,
        "final": 0.0,
        "steady_state": 0.0,
    }
    assert m["settling_time"] == pytest.approx(4.5)  # settling is judged in task space


def test_settling_edge_cases():
    t = np.arange(5) * 1.0
    assert settling_time(t, np.zeros((5, 2))) == 0.0  # never outside the band
    assert math.isnan(settling_time(t, np.c_[np.arange(5.0), np.zeros(5)]))  # still growing
    assert math.isnan(settling_time(t, np.full((5, 2), np.nan)))
    empty = error_metrics(t[:0], np.zeros((0, 2)))
    assert all(math.isnan(v) for v in empty.values())
