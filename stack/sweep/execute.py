"""Running a sweep's points: one rollout each, on local processes or a Dask cluster.

Each point is ``stack.scenario.run(apply_point(base, values, seed))`` followed by the linear
stability analysis of the same built setup (:mod:`stack.sweep.stability`); its row holds the
metrics of ``RunLog.metrics()``, the verdict and, for a point that diverged or raised, the
one-line message (the sweep goes on). The result of a point depends only on the base scenario,
its values and its seed, so the table is the same whatever the backend and worker count.

Backends
--------
``local``  ``concurrent.futures.ProcessPoolExecutor`` with the "spawn" start method (a fresh
           interpreter per worker: safe with Pinocchio); with one worker the points run in this
           process. Workers ignore SIGINT: Ctrl-C is handled here (pending points cancelled,
           workers stopped, finished rows kept).
``dask``   an existing ``distributed`` scheduler (``--dask tcp://host:8786``; its workers must
           be able to import ``stack``), or ``--dask local``: a ``distributed.LocalCluster``
           of ``workers`` processes with one thread each, on 127.0.0.1 with no dashboard,
           closed at the end.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from stack.errors import InvalidArgument, StackError
from stack.scenario import Scenario, run
from stack.sweep.grid import Point, apply_point
from stack.sweep.results import METRICS


@dataclass(frozen=True)
class Task:
    """What a worker needs for one point (picklable)."""

    base: Scenario
    point: Point
    stability_samples: int = 5


class WorkersLost(StackError):
    """The worker processes died before every point finished (the finished ones are kept)."""


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if isinstance(exc, StackError):
        return text or type(exc).__name__
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def flatten_metrics(metrics: dict) -> dict:
    out = {}
    for space in ("joint", "task"):
        block = metrics.get(space)
        for key in ("rms", "max", "final", "steady_state"):
            out[f"{space}_{key}"] = None if block is None else float(block[key])
    for key in ("settling_time", "effort", "saturated_time"):
        out[key] = float(metrics[key])
    out["diverged"] = bool(metrics["diverged"])
    return out


def evaluate(task: Task) -> dict:
    """The row of one point: never raises for a failing point (its message goes in ``error``)."""
    point = task.point
    row: dict = {"point": point.index, **point.values, "seed": point.seed}
    row.update(dict.fromkeys(METRICS))
    row.update(linear_stable=None, max_real_eig=None, error=None)
    errors = []
    with np.errstate(all="ignore"):
        try:
            scenario = apply_point(task.base, point.values, point.seed)
            log, setup = run(scenario)
        except Exception as exc:  # recorded: the sweep goes on
            row["error"] = _one_line(exc)
            return row
        row.update(flatten_metrics(log.metrics()))
        if log.diverged:
            errors.append(str(log.divergence_error()))
        if task.stability_samples > 0:
            from stack.sweep.stability import linearise

            try:
                lin = linearise(setup, samples=task.stability_samples)
                row["linear_stable"] = lin.stable
                m = lin.max_real
                row["max_real_eig"] = m if np.isfinite(m) else float("nan")
            except Exception as exc:
                errors.append(f"stability analysis failed: {_one_line(exc)}")
    row["error"] = "; ".join(errors) or None
    return row


# --------------------------------------------------------------------------- backends
def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_local(tasks: list[Task], workers: int, on_row: Callable[[dict], None]) -> None:
    """Evaluate ``tasks`` on ``workers`` local processes, calling ``on_row`` as each finishes."""
    if workers <= 1 or len(tasks) <= 1:
        for task in tasks:
            on_row(evaluate(task))
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    context = multiprocessing.get_context("spawn")
    executor = ProcessPoolExecutor(
        max_workers=min(workers, len(tasks)), mp_context=context, initializer=_ignore_sigint
    )
    clean = False
    try:
        futures = [executor.submit(evaluate, task) for task in tasks]
        try:
            for future in as_completed(futures):
                on_row(future.result())
        except BrokenProcessPool:
            raise WorkersLost(
                "a worker process died (killed or crashed); the finished points are saved: "
                "run the same command again to resume"
            ) from None
        clean = True
    finally:
        if clean:
            executor.shutdown(wait=True)
        else:
            _stop(executor)


def _stop(executor) -> None:
    """Cancel what has not started and stop the worker processes (ours) now."""
    processes = list(getattr(executor, "_processes", {}).values())
    executor.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(timeout=5)


def dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def run_dask(
    tasks: list[Task], address: str, workers: int, on_row: Callable[[dict], None]
) -> None:
    """Evaluate ``tasks`` on a Dask cluster (``address`` or "local"), rows as they finish."""
    if not dask_available():
        raise InvalidArgument(
            "--dask needs the distributed package: python -m pip install 'dask[distributed]'"
        )
    import logging

    from distributed import Client, LocalCluster, as_completed
    from distributed.client import FutureCancelledError

    try:
        from distributed.scheduler import KilledWorker
    except ImportError:  # pragma: no cover - older layouts
        from distributed import KilledWorker

    cluster = None
    try:
        if address == "local":
            cluster = LocalCluster(
                n_workers=max(1, workers),
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            client = Client(cluster)
        else:
            try:
                client = Client(address, timeout="20s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise InvalidArgument(
                    f"cannot reach the Dask scheduler at {address!r}: {_one_line(exc)}"
                ) from None
        try:
            token = f"{os.getpid()}-{time.time_ns()}"
            futures = [
                client.submit(evaluate, task, key=f"stack-sweep-{token}-{task.point.index}",
                              pure=False)
                for task in tasks
            ]
            by_key = {f.key: t for f, t in zip(futures, tasks)}
            try:
                for future in as_completed(futures):
                    try:
                        row = future.result()
                    except KilledWorker as exc:
                        row = _failed_row(by_key[future.key], exc)
                    on_row(row)
            except BaseException:
                client.cancel(futures)
                raise
        finally:
            try:
                client.close()
            except (FutureCancelledError, OSError, TimeoutError):
                pass
    finally:
        if cluster is not None:
            cluster.close()


def _failed_row(task: Task, exc: BaseException) -> dict:
    point = task.point
    row = {"point": point.index, **point.values, "seed": point.seed}
    row.update(dict.fromkeys(METRICS))
    row.update(
        linear_stable=None,
        max_real_eig=None,
        error=f"worker died running this point: {_one_line(exc)}",
    )
    return row


class Progress:
    """``[####....] 12/40 points`` on stderr, only when stderr is a terminal."""

    def __init__(self, total: int, done: int = 0, enabled: bool = True):
        self.total, self.done = total, done
        self.enabled = enabled and sys.stderr.isatty()
        self.started = time.perf_counter()
        self.show()

    def step(self) -> None:
        self.done += 1
        self.show()

    def show(self) -> None:
        if not self.enabled or self.total == 0:
            return
        width = 30
        filled = int(width * self.done / self.total)
        elapsed = time.perf_counter() - self.started
        sys.stderr.write(
            f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} points "
            f"({elapsed:.0f} s)"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\r" + " " * 60 + "\r")
            sys.stderr.flush()


def execute(
    tasks: Iterable[Task],
    *,
    workers: int,
    dask: str | None,
    on_row: Callable[[dict], None],
) -> None:
    tasks = list(tasks)
    if not tasks:
        return
    if dask:
        run_dask(tasks, dask, workers, on_row)
    else:
        run_local(tasks, workers, on_row)
