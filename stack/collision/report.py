"""A run's collision record: summary.json's ``metrics.collision`` and its printed line.

From the per-step ``d_min`` [m] (the smallest signed distance over the pairs, at each logged
step) and its pair: ``time_below_margin`` [s] (dt × the steps with d_min < the safety margin),
``time_in_contact`` [s] (d_min ≤ 0), ``d_min`` (the run's smallest, its ``pair`` — the two
geometries' names — and ``time`` [s]), ``penetration`` (the deepest: ``depth`` = −d_min [m] > 0,
its ``pair`` and ``time``; null when nothing penetrated), ``margin`` [m], ``pairs`` (how many
were checked).
"""

from __future__ import annotations

import numpy as np


def collision_metrics(t: np.ndarray, d_min: np.ndarray, pair: np.ndarray, names: list,
                      margin: float, dt: float) -> dict:
    """``metrics.collision`` (the module docstring) of one run's per-step record."""
    out = {"margin": float(margin), "pairs": len(names), "time_below_margin": 0.0,
           "time_in_contact": 0.0, "d_min": None, "penetration": None}
    finite = np.isfinite(d_min)
    if not len(names) or not finite.any():
        return out
    out["time_below_margin"] = float(np.count_nonzero(d_min[finite] < margin) * dt)
    out["time_in_contact"] = float(np.count_nonzero(d_min[finite] <= 0.0) * dt)
    k = int(np.flatnonzero(finite)[np.argmin(d_min[finite])])
    closest = {"distance": float(d_min[k]), "pair": list(names[int(pair[k])]),
               "time": float(t[k])}
    out["d_min"] = closest
    if d_min[k] < 0:
        out["penetration"] = {"depth": -closest["distance"], "pair": closest["pair"],
                              "time": closest["time"]}
    return out


def collision_lines(collision: dict | None) -> list[str]:
    """The summary's line for ``metrics.collision`` (none when the run checked no pairs)."""
    if not collision or not collision.get("pairs") or collision.get("d_min") is None:
        return []
    margin_mm = collision["margin"] * 1e3
    below = (f"{collision['time_below_margin']:.3g} s below the {margin_mm:g} mm margin")
    hit = collision["penetration"]
    if hit is not None:
        a, b = hit["pair"]
        return [f"collision: PENETRATED {hit['depth'] * 1e3:.3g} mm ({a} into {b}) at "
                f"t = {hit['time']:.4g} s; {collision['time_in_contact']:.3g} s in contact, "
                f"{below}"]
    closest = collision["d_min"]
    a, b = closest["pair"]
    return [f"collision: none; closest {closest['distance'] * 1e3:.3g} mm ({a} to {b}) at "
            f"t = {closest['time']:.4g} s, {below}"]


class Recorder:
    """The per-step record of a run's blocks (the runner's): ``add`` gives a block's columns
    (``d_min``, ``d_min_pair``, ``d_witness``), ``metrics`` the whole run's."""

    def __init__(self, collision):
        self.collision = collision
        self.t, self.d_min, self.pair = [], [], []

    def add(self, t: np.ndarray, Q: np.ndarray) -> dict[str, np.ndarray]:
        record = self.collision.record(Q)
        self.t.append(t)
        self.d_min.append(record["d_min"])
        self.pair.append(record["d_min_pair"])
        return record

    def metrics(self, dt: float) -> dict:
        c = self.collision
        joined = [np.concatenate(x) if x else np.zeros(0) for x in (self.t, self.d_min,
                                                                     self.pair)]
        return collision_metrics(*joined, c.names, c.margin, dt)


def record_run(collision, log) -> None:
    """A whole log's collision columns (``log.extra``) and ``log.collision`` (its metrics)."""
    if collision is None or not len(log.t):
        return
    recorder = Recorder(collision)
    log.extra = {**(log.extra or {}), **recorder.add(log.t, log.q)}
    log.collision = recorder.metrics(log.dt)
