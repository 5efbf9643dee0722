"""The bench's memory and batched-rollout blocks: what a long run keeps beyond its log, and
rollout-steps per second of the batched computed torque against the single-rollout loop."""

from __future__ import annotations

import tracemalloc

import numpy as np

from stack.batch import BatchPlant, make_batch_controller, simulate_batch
from stack.bench.timing import run_time
from stack.presets import preset
from stack.scenario import build
from stack.sim import simulate


def memory_growth() -> dict:
    """Peak traced memory of E6 runs of 5 s and 20 s, less their preallocated log arrays."""
    out = {}
    for duration in (5.0, 20.0):
        setup = build(preset("report-e6").replace(dt=1e-3, duration=duration))
        tracemalloc.start()
        log = simulate(setup.controller, setup.plant, setup.reference, setup.t, setup.q0,
                       integrator="report")
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        arrays = sum(a.nbytes for a in (log.q, log.v, log.tau, log.tau_cmd))
        out[f"{duration:g} s"] = {"steps": len(log.t), "peak_bytes": peak,
                                  "log_bytes": arrays, "other_bytes": peak - arrays}
    return out


def batched(batches=(1, 16, 64, 256, 1024), threads=(1, 2), duration=2.0) -> list[dict]:
    rows = []
    setup = build(preset("report-e6").replace(duration=duration))
    robot, t, ref = setup.robot, setup.t, setup.reference
    single = run_time(lambda: simulate(setup.controller, setup.plant, ref, t, setup.q0,
                                        integrator="report"))
    single_rate = len(t) / single  # rollout-steps per second of the single-rollout loop
    for th in threads:
        for B in batches:
            ctrl = make_batch_controller("computed-torque", robot, B,
                                         kp=np.linspace(2, 8, B), kd=4.0, threads=th)
            plant = BatchPlant(robot.model, B, threads=th)
            q0 = np.repeat(setup.q0[:, None], B, axis=1)
            elapsed = run_time(lambda c=ctrl, p=plant, q=q0: simulate_batch(
                c, p, ref, t, q, integrator="report"), repeats=2)
            rate = B * len(t) / elapsed
            rows.append({"B": B, "threads": th, "us_per_step": elapsed / len(t) * 1e6,
                         "rollout_steps_per_s": rate, "speedup_vs_single": rate / single_rate})
    return rows
