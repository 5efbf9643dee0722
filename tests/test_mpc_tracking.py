"""The mpc law's tracking under limits, over the whole runs the docs quote (docs/mpc.md):
mpc-panda-circle against qp-inverse-dynamics, and the fast circle (mpc-fast-circle) against
the QP law and clipped operational space. Each limit is checked at every logged step on the
plant's own limits (the limits the run's summary reports), not the law's tightened copy."""

import numpy as np
import pytest

from stack.presets import preset
from stack.scenario import run


def _rms(log) -> float:
    return float(np.sqrt(np.mean(np.sum(log.task_errors() ** 2, axis=1))))


def _excess(log, setup) -> dict:
    """The largest excess over each limit at any step [rad/s, rad, N·m] (≤ 0: kept)."""
    lim = setup.plant.limits
    return {"velocity": float((np.abs(log.v) - lim.v_max).max()),
            "position": float(max((log.q - lim.q_max).max(), (lim.q_min - log.q).max())),
            "torque": float((np.abs(log.tau) - lim.tau_max).max())}


@pytest.fixture(scope="module")
def panda_circle():
    mpc = run(preset("mpc-panda-circle"))
    qp = run(preset("mpc-panda-circle").replace(controller="qp-inverse-dynamics",
                                                 mpc_solver=None))
    return mpc, qp


def test_mpc_panda_circle_keeps_every_limit_and_beats_the_qp_law(panda_circle):
    """10 s of limits-panda-circle: CSQP with the limit filter keeps every limit at every
    step, and its task RMS is below qp-inverse-dynamics' (measured 3.4 mm against 5.73 mm;
    the issue asks for within 1.5×, and below where the MPC can get there)."""
    (mpc, mpc_setup), (qp, _) = panda_circle
    assert mpc.divergence is None and qp.divergence is None
    assert mpc.t[-1] >= 10.0 - 2 * mpc_setup.scenario.dt  # the whole run
    for name, excess in _excess(mpc, mpc_setup).items():
        assert excess <= 1e-9, (name, excess)
    assert _rms(mpc) < _rms(qp), (_rms(mpc), _rms(qp))
    assert _rms(mpc) <= 0.7 * 5.73e-3  # the figure docs/mpc.md quotes (3.4 mm measured)


@pytest.fixture(scope="module")
def fast_circle():
    base = preset("mpc-fast-circle")
    runs = {"mpc": base,
            "mpc-torque-only": base.replace(velocity_limit="none"),
            "qp": base.replace(controller="qp-inverse-dynamics", mpc_solver=None),
            "clipped": base.replace(controller="operational-space", mpc_solver=None)}
    return {name: run(s) for name, s in runs.items()}


def test_on_the_fast_circle_mpc_keeps_every_limit_and_beats_the_qp_law(fast_circle):
    """r 5 cm, ω 14 rad/s, limits at 0.35×, from rest, 3 s: the QP law's one-step optimum
    falls behind (measured 58.6 mm RMS; where its torque and acceleration bounds conflict it
    relaxes the latter, 0.31 rad/s over a velocity limit for 0.1 s); the MPC keeps every
    limit at every step and tracks to a fraction of it (9.7 mm)."""
    log, setup = fast_circle["mpc"]
    for name, excess in _excess(log, setup).items():
        assert excess <= 1e-9, (name, excess)
    qp, _ = fast_circle["qp"]
    assert _rms(log) < 0.25 * _rms(qp), (_rms(log), _rms(qp))


def test_on_the_fast_circle_torque_bounds_only_mpc_beats_clipping(fast_circle):
    """With --velocity-limit none the MPC keeps the torque bounds alone and tracks well below
    clipped operational space, which breaks the velocity limits by several rad/s."""
    log, setup = fast_circle["mpc-torque-only"]
    assert _excess(log, setup)["torque"] <= 1e-9
    clipped, clipped_setup = fast_circle["clipped"]
    assert _excess(clipped, clipped_setup)["velocity"] > 1.0  # [rad/s]: what clipping breaks
    assert _rms(log) < 0.25 * _rms(clipped), (_rms(log), _rms(clipped))  # 2.2 against 16.6 mm
    assert _rms(fast_circle["mpc"][0]) < _rms(clipped)  # and, keeping every limit, 9.7 mm


def test_at_1_khz_a_solve_every_10_periods_keeps_every_limit_and_beats_the_qp_law():
    """The 10 s of mpc-panda-circle at a 1 kHz control rate with a CSQP solve every 10th
    period (the knots' 10 ms) and the plan's Riccati feedback in between (the run docs/mpc.md
    times faster than real time): every limit kept at every step, one solve in ten steps, and
    the task RMS below qp-inverse-dynamics' 5.73 mm at 500 Hz (measured 4.19 mm; 3.28 mm
    with a solve at every period)."""
    log, setup = run(preset("mpc-panda-circle").replace(dt=0.001, mpc_every=10))
    assert log.divergence is None and log.t[-1] >= 10.0 - 2e-3  # the whole run
    for name, excess in _excess(log, setup).items():
        assert excess <= 1e-9, (name, excess)
    solved = np.asarray(setup.controller.diagnostics()["mpc_solved"])
    assert solved.sum() == int(np.ceil(len(solved) / 10))  # steps 0, 10, 20, …
    assert _rms(log) < 5.73e-3 and _rms(log) <= 4.5e-3, _rms(log)
