"""The learned residual's figures: µs per prediction and training seconds.

For each arm (the 2-DOF arm and UR5) a 10 s run at 1 kHz of computed torque on a plant 30 %
heavier with a 0.5 kg payload, a joint spring (K = 2 N·m/rad about home) and a ripple
(0.3 N·m, 4/rad) on every joint (the 2-DOF arm's E6 sine, UR5's sine about home, each arm's
tuned gains) is logged and learned (:func:`stack.learning.data.samples_of` and
:func:`stack.learning.fit.fit_residual`, the defaults: M ≤ 100, no restart): ``train_s`` is
that time. Then, at the run's own inputs, ``mean_us``: r̂ alone (what a control step
computes, :meth:`~stack.learning.residual.ResidualModel.mean_one`), ``mean_sigma_us``: r̂
and σ̂ (``predict_one``), ``law_us`` and ``ct_us``: the learned law's whole step and computed
torque's (Python bodies), each the best of 5 batches.
"""

from __future__ import annotations

import time
from functools import partial

import numpy as np

from stack.bench.timing import best_times

ARMS = ("two_link", "ur5")
TARGET_US = {"two_link": 30.0, "ur5": 60.0}  # a prediction per step
TARGET_TRAIN_S = 10.0  # for 10 s of 1 kHz data


def _learned(arm: str, duration: float):
    from stack.identification.regressor import model_parameters
    from stack.learning.data import samples_of
    from stack.learning.fit import fit_residual
    from stack.scenario import Scenario, run

    scenario = Scenario(robot=arm, space="joint", controller="computed-torque", dt=1e-3,
                        duration=duration, mass_scale=1.3, payload=0.5,
                        trajectory="report-sine" if arm == "two_link" else None,
                        q0=[0.0, np.pi / 12] if arm == "two_link" else "ref",
                        torque_limit="none", joint_spring=(2.0, 0.0),
                        torque_ripple=(0.3, 4.0))
    if arm != "two_link":  # (about home: the spring's rest position is the arm's home)
        from stack.model.robot import load_robot

        scenario = scenario.replace(joint_spring=(2.0, load_robot(arm).home.tolist()))
    log, setup = run(scenario)
    robot = setup.robot
    record = {"t": log.t, "q": log.q, "tau": log.tau, "dt": np.array(log.dt)}
    meta = {"robot": robot.name, "joints": robot.joint_names, "gravity": 9.81,
            "model_theta": model_parameters(robot.model).tolist()}
    import sklearn.gaussian_process  # noqa: F401 (its import is not training time)

    start = time.perf_counter()
    fit = fit_residual(samples_of(robot.model, record), meta)
    return fit, time.perf_counter() - start, setup, log


def learning_figures(number: int = 2000, duration: float = 10.0) -> list[dict]:
    from stack.controllers.joint import ComputedTorque
    from stack.controllers.learned import LearnedComputedTorque

    rows = []
    for arm in ARMS:
        fit, train_s, setup, log = _learned(arm, duration)
        model, robot = fit.model, setup.robot
        k = len(log.t) // 2
        ref = setup.reference.at(k)
        q, v = log.q[k], log.v[k]
        x = np.concatenate([ref.q, ref.v, ref.a])
        gains = setup.controller.gains
        law = LearnedComputedTorque(robot, gains["kp"], gains["kd"], residual=model)
        ct = ComputedTorque(robot, gains["kp"], gains["kd"])
        for c in (law, ct):
            c.reset(1e-3)
        calls = [partial(model.mean_one, x), partial(model.predict_one, x),
                 partial(law.compute, 0.0, q, v, ref), partial(ct.compute, 0.0, q, v, ref)]
        mean_us, both_us, law_us, ct_us = best_times(calls, number)
        r = fit.report
        rows.append({"arm": arm, "nv": robot.nv, "inducing": model.size,
                     "samples": r["samples"]["training"], "data_s": duration,
                     "train_s": train_s, "mean_us": mean_us, "mean_sigma_us": both_us,
                     "law_us": law_us, "ct_us": ct_us, "target_us": TARGET_US[arm],
                     "heldout_rms_before": r["heldout_rms"]["before_all"],
                     "heldout_rms_after": r["heldout_rms"]["after_all"],
                     "within_2_sigma": r["calibration"]["within_2_sigma_all"]})
    return rows


def format_learning(rows: list[dict]) -> list[str]:
    lines = ["", "learned residual (GP, M inducing): µs per prediction, training s for "
             f"{rows[0]['data_s']:g} s of 1 kHz data (target ≤ {TARGET_TRAIN_S:g} s)",
             f"{'arm':9s} {'M':>4s} {'r̂ µs':>7s} {'target':>6s} {'r̂+σ̂ µs':>8s} "
             f"{'law µs':>7s} {'CT µs':>6s} {'train s':>7s} {'RMS before→after [N·m]':>24s} "
             f"{'≤2σ':>5s}"]
    for r in rows:
        lines.append(f"{r['arm']:9s} {r['inducing']:4d} {r['mean_us']:7.1f} "
                     f"{r['target_us']:6.0f} {r['mean_sigma_us']:8.1f} {r['law_us']:7.1f} "
                     f"{r['ct_us']:6.1f} {r['train_s']:7.2f} "
                     f"{r['heldout_rms_before']:11.3g} → {r['heldout_rms_after']:<10.3g} "
                     f"{100 * r['within_2_sigma']:4.0f}%")
    return lines
