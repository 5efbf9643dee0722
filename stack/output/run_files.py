"""The files a run writes into its folder, named in one place: the log writes them, the plots
draw them and the command line's overwrite rule looks for them."""

from __future__ import annotations

import shutil
from pathlib import Path

LOG_FILES = ("log.csv", "log.npz", "summary.json")  # summary.json last: written when whole
PLOT_FILES = ("joints.png", "joint_errors.png", "torques.png", "task_path.png",
              "task_errors.png")
JOURNAL = "journal"  # the folder of a run in progress (stack.output.journal): left by an abort


def earlier_run(folder: str | Path) -> list[str]:
    """The names of a run's log files already in ``folder`` (empty: it holds no run)."""
    folder = Path(folder)
    return [name for name in (*LOG_FILES, JOURNAL) if (folder / name).exists()]


def clear_run(folder: str | Path) -> None:
    """Remove an earlier run's files from ``folder`` (and nothing else), so that a new run
    written there is not mixed with its plots."""
    for name in (*LOG_FILES, *PLOT_FILES):
        (Path(folder) / name).unlink(missing_ok=True)
    shutil.rmtree(Path(folder) / JOURNAL, ignore_errors=True)
