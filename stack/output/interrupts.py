"""SIGINT and SIGTERM as exceptions the command line answers, and saves they cannot cut.

Python turns SIGINT into KeyboardInterrupt; :func:`handled` turns SIGTERM into
:class:`Terminated`, a KeyboardInterrupt too, so that the simulation loop stops at the step it
is in for either (and returns what it has, see :mod:`stack.sim.runner`). :func:`deferred` holds
both signals back while outputs are written and raises the first one received once they are.
Exit statuses follow the shell's 128 + signal number: 130 for SIGINT, 143 for SIGTERM.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys

EXIT_SIGINT, EXIT_SIGTERM = 128 + signal.SIGINT, 128 + signal.SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Python raises KeyboardInterrupt for SIGINT."""


def _raise_terminated(signum, frame):
    raise Terminated()


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def handled():
    """SIGTERM raises :class:`Terminated` inside the block (SIGINT raises KeyboardInterrupt as
    always); a no-op off the main thread, where signals cannot be handled."""
    if not _main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def deferred():
    """SIGINT and SIGTERM wait until the block ends (a file being written is finished), then
    the first one received is raised; a signal that was ignored stays ignored."""
    if not _main_thread():
        yield
        return
    pending: list[int] = []
    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(signum)
        if handler is not signal.SIG_IGN:
            previous[signum] = signal.signal(signum, lambda s, f: pending.append(s))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if pending:
        raise Terminated() if pending[0] == signal.SIGTERM else KeyboardInterrupt()


def was_terminated(exc: BaseException | None) -> bool:
    """Whether ``exc`` (or what caused it) is a SIGTERM rather than a Ctrl-C."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, Terminated):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def signal_name(exc: BaseException) -> str:
    return "SIGTERM" if was_terminated(exc) else "SIGINT"


def exit_status(exc: BaseException) -> int:
    """130 for a Ctrl-C (SIGINT), 143 for SIGTERM."""
    return EXIT_SIGTERM if was_terminated(exc) else EXIT_SIGINT


def quiet_broken_pipe() -> None:
    """After the reader of stdout went away (``track.py | head``): send what is left to
    /dev/null, so that the interpreter's final flush does not fail with a traceback."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass
