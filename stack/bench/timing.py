"""Best-of-batches timing for the benchmarks (``stack.bench.rows``, ``stack.bench.qp``)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def best_time(f: Callable[[], object], number: int, repeats: int = 5) -> float:
    """Best per-call time [µs] of ``f`` over ``repeats`` batches of ``number`` calls."""
    return best_times([f], number, repeats)[0]


def best_times(fs: list[Callable[[], object]], number: int, repeats: int = 5) -> list[float]:
    """Best per-call time [µs] of each of ``fs``, their batches interleaved so that a slow
    spell of the machine falls on all of them alike."""
    for f in fs:
        f()
    best = [np.inf] * len(fs)
    for _ in range(repeats):
        for i, f in enumerate(fs):
            start = time.perf_counter()
            for _ in range(number):
                f()
            best[i] = min(best[i], (time.perf_counter() - start) / number)
    return [b * 1e6 for b in best]


def run_time(f: Callable[[], object], repeats: int = 5) -> float:
    """The best of ``repeats`` wall times of one call of ``f`` [s]."""
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - start)
    return best
