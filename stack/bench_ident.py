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


def format_adaptive(latency: list[dict]) -> list[str]:
    """The adaptive law beside computed torque, per arm, on the same backend (rows of
    ``stack.bench.control_latency``)."""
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
