"""The run's plots drawn by a child process that imports matplotlib while the run simulates.

Importing matplotlib costs about as long as building and simulating the main job; on a
machine with two cores the two overlap. :func:`start` forks a child (Linux and other POSIX
systems) that imports :mod:`stack.plots` and waits; :meth:`PlotChild.render` sends it the
finished log through a pipe, waits for it to write the PNG files and returns their paths, or
raises the OSError it met. Where there is no ``fork`` (or one child cannot be made), the
plots are drawn in this process instead, with the same result. ``scripts/track.py`` forks it
first of all (:func:`start_early`), before this process imports Pinocchio.

The child draws every other plot in a second process it forks once matplotlib is imported
(:func:`_draw_shared`), so that two cores draw at once. Each ends with ``os._exit`` (no exit
handlers of the parent run in it) as soon as its job is done, when the parent closes the pipe
without sending a log, or when the parent dies.
"""

from __future__ import annotations

import gc
import os
import pickle
import signal
import sys
from pathlib import Path


def _child(jobs: int, results: int) -> None:  # pragma: no cover - runs in the forked child
    status = 1
    gc.disable()  # a short life that makes many objects: collecting them only costs time
    try:
        from stack.plots import plot_jobs  # the import this child exists to do early

        with os.fdopen(jobs, "rb") as pipe:
            job = pipe.read()
        if not job:  # the parent cancelled
            status = 0
            return
        log, directory = pickle.loads(job)
        try:
            answer = ("ok", _draw_shared(plot_jobs(log, directory)))
        except OSError as exc:
            answer = ("oserror", (exc.errno, exc.strerror, exc.filename))
        with os.fdopen(results, "wb") as pipe:
            pipe.write(pickle.dumps(answer))
        status = 0
    except BaseException:  # anything else: the parent sees no answer and says so
        status = 1
    finally:
        os._exit(status)


def _draw_shared(jobs: list) -> list[str]:  # pragma: no cover - runs in the forked child
    """Draw the plots, every other one in a second process forked from this one (matplotlib
    imported already, so it costs no import): two cores draw at once. The paths come back in
    the jobs' order; an OSError in either process is raised here."""
    if len(jobs) < 2:
        return [str(draw()) for draw in jobs]
    read, write = os.pipe()
    try:
        pid = os.fork()
    except OSError:
        os.close(read)
        os.close(write)
        return [str(draw()) for draw in jobs]
    if pid == 0:  # the second process
        os.close(read)
        status = 1
        try:
            try:
                answer = ("ok", [str(draw()) for draw in jobs[1::2]])
            except OSError as exc:
                answer = ("oserror", (exc.errno, exc.strerror, exc.filename))
            with os.fdopen(write, "wb") as pipe:
                pipe.write(pickle.dumps(answer))
            status = 0
        finally:
            os._exit(status)
    os.close(write)
    try:
        mine = [str(draw()) for draw in jobs[0::2]]
    finally:
        with os.fdopen(read, "rb") as pipe:
            data = pipe.read()
        os.waitpid(pid, 0)
    if not data:
        raise OSError(0, "the second plotting process failed")
    kind, value = pickle.loads(data)
    if kind == "oserror":
        raise OSError(*value)
    paths = [""] * len(jobs)
    paths[0::2], paths[1::2] = mine, value
    return paths


class PlotChild:
    """A forked plotting process, or None in ``pid`` when plots are drawn in this process."""

    def __init__(self, pid: int | None, jobs: int | None, results: int | None):
        self.pid, self._jobs, self._results = pid, jobs, results

    def render(self, log, directory: Path) -> list[Path]:
        """Draw every plot of ``log`` into ``directory``; raises OSError as plot_run would."""
        if self.pid is None:
            from stack.plots import plot_run

            return plot_run(log, directory)
        with os.fdopen(self._jobs, "wb") as pipe:
            pipe.write(pickle.dumps((log, Path(directory))))
        self._jobs = None
        with os.fdopen(self._results, "rb") as pipe:
            answer = pipe.read()
        self._results = None
        _, status = os.waitpid(self.pid, 0)
        self.pid = None
        gc.unfreeze()  # (see start)
        if not answer:
            raise OSError(0, f"the plotting process failed (exit status {status >> 8})")
        kind, value = pickle.loads(answer)
        if kind == "oserror":
            raise OSError(*value)
        return [Path(p) for p in value]

    def cancel(self) -> None:
        """Stop the child without plots (the run failed or there is nothing to plot); nothing
        happens after a render, which has waited for the child already."""
        for fd in (self._jobs, self._results):
            if fd is not None:
                os.close(fd)
        self._jobs = self._results = None
        if self.pid is not None:
            try:
                os.kill(self.pid, signal.SIGKILL)  # it may be still importing: it saves nothing
            except ProcessLookupError:
                pass
            os.waitpid(self.pid, 0)
            self.pid = None
            gc.unfreeze()


# flags after which track.py draws no plots (or exits before any run)
_NO_PLOTS = ("--no-plot", "-h", "--help", "--interactive", "--list-robots",
             "--list-controllers", "--list-trajectories", "--list-presets")


def start_early(argv: list[str]) -> PlotChild | None:
    """The plotting child of ``track.py``, forked before the run's imports (Pinocchio) when
    its flags ask for plots: its matplotlib import then overlaps them too. None otherwise."""
    if any(arg in _NO_PLOTS for arg in argv):
        return None
    return start()


def start() -> PlotChild:
    """A plotting child forked now; an in-process stand-in where forking is not possible."""
    if not hasattr(os, "fork") or sys.platform == "darwin":  # (fork is unsafe on macOS)
        return PlotChild(None, None, None)
    job_read, job_write = os.pipe()
    result_read, result_write = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    # the objects made so far (the imports) are left out of collections until the child is
    # done: both processes collect less, and the child's pages stay shared (Python's advice
    # before fork); PlotChild.render and cancel unfreeze them
    gc.freeze()
    try:
        pid = os.fork()
    except OSError:
        for fd in (job_read, job_write, result_read, result_write):
            os.close(fd)
        return PlotChild(None, None, None)
    if pid == 0:  # pragma: no cover - the child
        os.close(job_write)
        os.close(result_read)
        _child(job_read, result_write)
    os.close(job_read)
    os.close(result_write)
    return PlotChild(pid, job_write, result_read)
