"""Bench rows of unknown models: the time to identify a UR5 from 10 s of data at 1 kHz, and
the adaptive law's µs per step beside computed torque's (:func:`format_adaptive`).

The recording (a simulated UR5 with a 1 kg payload and friction, excited by an optimised
Fourier series) is made once; what is timed is what ``identify.py`` does with the data:
differentiation (and, with noise, filtering and decimation), the weighted least squares and
the physically consistent log-Cholesky fit. Best of ``repeats``; the base-parameter structure
(:func:`~stack.identification.regressor.base_parameters`, a property of the model) is timed
apart.
"""

from __future__ import annotations

import time

TARGET_S = 2.0


def identification_time(repeats: int = 3) -> dict:
    import stack
    from stack.identification.consistent import consistent_parameters
    from stack.identification.estimate import derivatives, estimate
    from stack.identification.excitation import optimise_excitation
    from stack.identification.experiment import measured, record
    from stack.identification.regressor import base_parameters
    from stack.sim import Friction, Mismatch, Plant

    robot = stack.load_robot("ur5")
    start = time.perf_counter()
    base = base_parameters(robot.model)
    base_s = time.perf_counter() - start
    plant = Plant(robot, friction=Friction.make(6, 0.5, 0.3), torque_limit="none",
                  mismatch=Mismatch(1.0, 1.0))
    excitation, _ = optimise_excitation(robot, plant.limits, base.columns, maxiter=30)
    clean = record(plant, excitation, 10.0, 1e-3)
    out = {"samples": len(clean.t), "base_parameters_s": base_s, "target_s": TARGET_S}
    for label, noise, cutoff in (("noise-free", (0.0, 0.0), None),
                                 ("noisy", (1e-5, 0.5), 20.0)):
        rec = measured(clean, noise, 0)
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            keep, q, v, a, tau = derivatives(rec.t, rec.q, rec.tau, rec.dt, cutoff)
            est = estimate(robot.model, base, q[keep], v[keep], a[keep], tau[keep])
            consistent_parameters(robot.model, base, est.beta, est.sigma)
            best = min(best, time.perf_counter() - start)
        out[label] = {"seconds": best, "samples_used": int(keep.sum())}
    return out


def format_ident(r: dict) -> list[str]:
    lines = ["", f"identification, UR5, 10 s at 1 kHz ({r['samples']} samples): best of runs "
             f"[s] (target ≤ {r['target_s']:g} s)"]
    for label in ("noise-free", "noisy"):
        x = r[label]
        lines.append(f"{label:11s} {x['seconds']:6.3f} s ({x['samples_used']} samples used)"
                     f" {'met' if x['seconds'] <= r['target_s'] else 'missed'}")
    lines.append(f"base-parameter structure (once per model) {r['base_parameters_s']:.3f} s")
    return lines


ADAPTIVE_TARGET = 3.0  # the adaptive law within 3× computed torque's µs per step
# Γ of the adaptive law's single-state rows: thousands of calls at one state would otherwise
# drive θ̂ far out of the consistent set (its projection along a run: adaptive_along)
ADAPTIVE_GAMMA = 1e-12


def single_state_options(name: str) -> dict:
    """The constructor options of law ``name`` in the single-state latency rows."""
    return {"gamma": ADAPTIVE_GAMMA} if name == "adaptive-computed-torque" else {}


def matrix_gamma_row(name, robot, task, q, v, ref, number) -> dict:
    """For the adaptive law, its µs per step (default backend) with a dense matrix Γ, as
    ``--gamma excitation`` gives: ``ours_matrix_gamma_us`` (no entry for other laws)."""
    import numpy as np

    from stack.bench.timing import best_times
    from stack.controllers.registry import make_controller

    if name != "adaptive-computed-torque":
        return {}
    law = make_controller(name, robot, task, gamma=ADAPTIVE_GAMMA * np.eye(10 * robot.nv))
    law.reset(1e-3)
    return {"ours_matrix_gamma_us": best_times([lambda f=law.step: f(0.0, q, v, ref)],
                                               number)[0]}


def format_adaptive(latency: list[dict]) -> list[str]:
    """The adaptive law beside computed torque, per arm, on the same backend (rows of
    ``stack.bench.rows.control_latency``)."""
    by = {(r["arm"], r["controller"]): r for r in latency}
    lines = []
    for (arm, name), r in by.items():
        ct = by.get((arm, "computed-torque"))
        if name != "adaptive-computed-torque" or ct is None:
            continue
        ours, py = r["ours_us"] / ct["ours_us"], r["python_us"] / ct["python_us"]
        shaped = r.get("ours_matrix_gamma_us", float("nan")) / ct["ours_us"]
        lines.append(f"adaptive / computed torque on {arm}: {ours:.2f}× ({r['backend']}), "
                     f"{shaped:.2f}× with a matrix Γ, {py:.2f}× (python); "
                     f"target ≤ {ADAPTIVE_TARGET:g}×"
                     + ("" if max(ours, shaped) <= ADAPTIVE_TARGET else ": over"))
    return lines


def adaptive_along(duration=None) -> list[dict]:
    """The adaptive law (default backend) on every state of a closed-loop run, beside
    computed torque on the same states: µs per step with θ̂ evolving and projected as in the
    run (the single state of ``control_latency`` starts from a consistent θ̂, where the
    projection is a Cholesky check per body). adaptive-pe (2-DOF, Γ shaped, 60 s at 1 ms)
    and UR5 under the E6 mismatch (defaults, 30 s at 10 ms), that one also projected on every
    step (``consistent:0``, where the default's layer is 1e-3)."""
    import numpy as np

    from stack.bench.qp import _time_each
    from stack.presets import preset
    from stack.scenario import Scenario, build, law_inputs

    ur5 = Scenario(robot="ur5", space="joint", duration=30.0,
                   controller="adaptive-computed-torque", mass_scale=1.3, payload=0.5)
    runs = {"adaptive-pe": preset("adaptive-pe"), "ur5-mismatch": ur5,
            "ur5-every-step": ur5.replace(projection="consistent:0")}
    rows = []
    for name, scenario in runs.items():
        if duration is not None:
            scenario = scenario.replace(duration=duration)
        states = law_inputs(scenario)
        law = build(scenario).controller
        classic = build(scenario.replace(controller="computed-torque", gamma=None,
                                          projection=None)).controller
        for c in (law, classic):
            c.reset(scenario.dt)
        law_us, classic_us = _time_each(law.step, states), _time_each(classic.step, states)
        record = law.projection_record()
        rows.append({"run": name, "arm": scenario.robot, "steps": len(states),
                     "backend": law.backend, "mean_us": float(law_us.mean()),
                     "p99_us": float(np.percentile(law_us, 99)),
                     "computed_torque_us": float(classic_us.mean()),
                     "ratio": float(law_us.mean() / classic_us.mean()),
                     "projected_share": record.get("active_steps", 0) / len(states),
                     "rounds_max": record.get("rounds_max", 0),
                     "capped_steps": record.get("capped_steps", 0)})
    return rows


def format_adaptive_along(rows: list[dict]) -> list[str]:
    lines = ["", "adaptive law along a run [µs per step]: mean, 99th percentile, computed "
             "torque's mean on the same states, their ratio; share of steps projected"]
    for r in rows:
        lines.append(f"{r['run']:14s} {r['arm']:9s} {r['mean_us']:7.2f} {r['p99_us']:7.2f} "
                     f"{r['computed_torque_us']:7.2f} {r['ratio']:5.2f}× ({r['backend']}); "
                     f"projected {100 * r['projected_share']:.0f} %, at most "
                     f"{r['rounds_max']} rounds, {r['capped_steps']} capped")
    return lines
