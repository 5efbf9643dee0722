"""A run's journal: its log's rows on disk as the run goes, so that a process that dies with
no Python left to save them (a library's ``abort()``: mim-solvers' CSQP can throw inside an
OpenMP region, docs/mpc.md) still leaves every step it took.

The journal is the folder ``OUT/journal/``: ``t.npy`` (the run's times [s]) and ``q.npy``,
``v.npy`` and, for a torque run, ``tau_cmd.npy``: NumPy arrays of one row per step, memory
mapped (a shared file mapping: the kernel keeps what was written whatever happens to the
process), NaN where a step was not reached. The runner writes into them as it writes its log;
a run that ends normally (or stops with its log: a divergence, Ctrl-C) removes the journal
after its files are written. ``python scripts/recover.py OUT`` turns a journal left behind
into ``OUT/log.npz`` (the rows reached) and removes it.

Which runs keep one: the laws that set ``may_abort`` (the mpc law), when their output folder
is known (``track.py``); the row's memory costs nothing more than the log's.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from stack.errors import InvalidArgument
from stack.output.run_files import JOURNAL as FOLDER

COLUMNS = ("q", "v", "tau_cmd")


class Journal:
    """The journal of a run of times ``t`` [s] into ``out_dir`` (see the module docstring)."""

    def __init__(self, out_dir: Path, t: np.ndarray, nq: int, nv: int, torque: bool,
                 about: dict | None = None):
        self.folder = Path(out_dir) / FOLDER
        self.folder.mkdir(parents=True, exist_ok=True)
        np.save(self.folder / "t.npy", np.asarray(t, dtype=float))
        n = len(t)
        shapes = {"q": (n, nq), "v": (n, nv)}
        if torque:
            shapes["tau_cmd"] = (n, nv)
        self.arrays = {}
        for name, shape in shapes.items():
            array = np.lib.format.open_memmap(self.folder / f"{name}.npy", mode="w+",
                                              dtype=float, shape=shape)
            array[:] = np.nan
            self.arrays[name] = array
        (self.folder / "journal.json").write_text(json.dumps(
            {"what": "the rows of a run in progress (stack.output.journal); "
                     "`python scripts/recover.py OUT` makes OUT/log.npz of them",
             **(about or {})}, indent=1))

    def close(self) -> None:
        """Detach the arrays (the run's log keeps copies) and remove the journal."""
        for array in self.arrays.values():
            array.flush()
        self.arrays = {}
        shutil.rmtree(self.folder, ignore_errors=True)


def journal_for(setup, out_dir: Path) -> Journal | None:
    """The journal of a built run into ``out_dir`` where its law ``may_abort`` and its log is
    whole (``log_every`` 1); None otherwise, or where the folder cannot be written (the run's
    own save then names the problem)."""
    if not getattr(setup.controller, "may_abort", False) or setup.scenario.log_every != 1:
        return None
    robot = setup.robot
    try:
        return Journal(out_dir, setup.t, robot.nq, robot.nv,
                       torque=setup.controller.command == "torque",
                       about={"controller": repr(setup.controller)})
    except OSError:
        return None


def recover(out_dir: Path) -> dict[str, np.ndarray]:
    """The rows a journal in ``out_dir`` holds: t [s], q, v (and tau_cmd) up to the last step
    whose state was written. Raises InvalidArgument when there is no journal."""
    folder = Path(out_dir) / FOLDER
    if not (folder / "t.npy").is_file():
        raise InvalidArgument(f"{out_dir}: no journal to recover (no {FOLDER}/t.npy): a run "
                              "that ends, even by an error or Ctrl-C, writes its own log")
    t = np.load(folder / "t.npy")
    arrays = {name: np.load(folder / f"{name}.npy") for name in COLUMNS
              if (folder / f"{name}.npy").is_file()}
    reached = np.all(np.isfinite(arrays["q"]), axis=1) & np.all(np.isfinite(arrays["v"]),
                                                                  axis=1)
    rows = int(np.argmin(reached)) if not reached.all() else len(t)
    out = {"t": t[:rows]}
    out.update({name: value[:rows] for name, value in arrays.items()})
    return out


def write_recovered(out_dir: Path) -> Path:
    """OUT/log.npz from the journal in ``out_dir`` (t, q, v, tau_cmd of the rows reached, and
    ``recovered`` = 1), then the journal removed; the path written."""
    arrays = recover(out_dir)
    path = Path(out_dir) / "log.npz"
    if path.exists():
        raise InvalidArgument(f"{path} exists: the run's own log was written; remove it to "
                              "recover the journal instead")
    np.savez(path, **arrays, recovered=np.array(1))
    shutil.rmtree(Path(out_dir) / FOLDER, ignore_errors=True)
    return path
