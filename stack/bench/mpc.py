"""The mpc law's benchmark figures: its step against the bare crocoddyl solve of its problem.

:func:`mpc_floor` is the floor of the law's row in the control-latency table: one iteration
of the same crocoddyl solver on the law's own problem (its references and x0 as the law
set them), from the plan the law holds, called directly (no reference preview, no warm-start
shift, no record). :func:`mpc_step` measures µs per step of the law and of that floor at a
state, for docs/mpc.md's figures.
"""

from __future__ import annotations

import time

import numpy as np


def mpc_floor(controller, q, v, ref):
    """A callable: the bare solve of ``controller``'s problem (see the module docstring);
    None for a law that is not the mpc law."""
    if not hasattr(controller, "mpc"):
        return None
    controller.compute(0.0, q, v, ref)  # (the first solve: the problem set up, a plan held)
    solver = type(controller.mpc.solver)(controller.mpc.problem)
    xs = [x.copy() for x in controller.mpc.solver.xs]
    us = [u.copy() for u in controller.mpc.solver.us]
    return lambda: solver.solve(xs, us, controller.iters, False)


def mpc_step(controller, q, v, ref, number: int = 200) -> dict:
    """Median µs of the law's step (each a solve at ``every`` = 1) and of its floor."""
    floor = mpc_floor(controller, q, v, ref)
    times = {"ours_us": [], "floor_us": []}
    dt = controller.dt or 1e-3
    for k in range(number):
        start = time.perf_counter()
        controller.compute((k + 1) * dt, q, v, ref)
        times["ours_us"].append((time.perf_counter() - start) * 1e6)
        start = time.perf_counter()
        floor()
        times["floor_us"].append((time.perf_counter() - start) * 1e6)
    out = {key: float(np.median(values)) for key, values in times.items()}
    out["ratio"] = out["ours_us"] / out["floor_us"]
    return out
