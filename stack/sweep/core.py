"""A sweep end to end: validate, describe (sweep.json), resume, run the points, write, plot."""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from stack.controllers.registry import law
from stack.errors import InvalidArgument
from stack.output.interrupts import deferred
from stack.scenario import DEFAULT_CONTROLLER, Scenario, build
from stack.sweep import stability
from stack.sweep.execute import Progress, Task, execute
from stack.sweep.grid import GAINS, SweepSpec, apply_point
from stack.sweep.results import ResultStore, check_or_write_spec, columns, write_spec


@dataclass
class SweepResult:
    directory: Path
    rows: list = field(default_factory=list)  # every point's row, sorted by index
    ran: int = 0  # points evaluated by this call
    resumed: int = 0  # points found already done
    plots: list = field(default_factory=list)

    @property
    def csv(self) -> Path:
        return self.directory / "results.csv"

    @property
    def diverged(self) -> int:
        return sum(1 for r in self.rows if r.get("diverged"))

    @property
    def failed(self) -> int:
        return sum(1 for r in self.rows if r.get("diverged") is None)


def validate(base: Scenario, spec: SweepSpec):
    """User mistakes before any point runs: a gain the controller lacks, a base that does
    not build (unknown arm, controller, trajectory, …). Returns the base's setup."""
    name = base.controller or DEFAULT_CONTROLLER.get(base.space, "")
    swept_gains = [p for p in spec.parameters if p in GAINS]
    if swept_gains and name:
        accepted = law(name).gain_flags
        missing = [g for g in swept_gains if g not in accepted]
        if missing:
            takes = ", ".join(accepted) if accepted else "no gains"
            raise InvalidArgument(
                f"cannot sweep {', '.join(missing)}: controller {name!r} takes {takes}"
            )
    swept_pairs = [p for p in spec.parameters  # one half of a pair the base must complete
                   if p in ("friction_b", "friction_c", "ripple_amplitude")]
    if swept_pairs:
        apply_point(base, dict.fromkeys(swept_pairs, 0.0), 0)  # raises, naming the way out
    return build(base)


def describe(base: Scenario, spec: SweepSpec, stability_samples: int) -> dict:
    """The identity of a sweep: what must match for a folder to be resumed."""
    name = base.controller or DEFAULT_CONTROLLER.get(base.space, "")
    return {
        "scenario": dataclasses.asdict(base),
        "law_source": law(name).source() if name else None,  # a user's law: its file's hash
        "sweep": spec.describe(),
        "stability": {
            "samples": stability_samples,
            "eps": stability.EPS,
            "tol": stability.TOL,
        },
        "columns": columns(spec.parameters),
    }


def run_sweep(
    base: Scenario,
    spec: SweepSpec,
    out: str | Path,
    *,
    workers: int | None = None,
    dask: str | None = None,
    stability_samples: int = stability.SAMPLES,
    plot: bool = True,
    metric: str | None = None,
    progress: bool = False,
    on_row: Callable[[dict], None] | None = None,
    command: list | None = None,
) -> SweepResult:
    """Run (or resume) the sweep ``spec`` about ``base`` into the folder ``out``.

    ``on_row(row)`` is called after each finished row is on disk (a hook: raising
    KeyboardInterrupt from it simulates Ctrl-C). KeyboardInterrupt and
    :class:`~stack.sweep.execute.WorkersLost` propagate once the finished rows are saved.
    """
    from stack import __version__

    out = Path(out)
    workers = int(workers) if workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise InvalidArgument(f"--workers must be ≥ 1, got {workers}")
    if stability_samples < 0:
        raise InvalidArgument(f"--stability-samples must be ≥ 0, got {stability_samples}")
    validate(base, spec)
    points = spec.points()
    description = {
        "identity": describe(base, spec, stability_samples),
        "version": __version__,
        "command": list(command) if command is not None else None,
        "backend": {"dask": dask} if dask else {"local": {"workers": workers}},
        "started": _dt.datetime.now().isoformat(timespec="seconds"),
        "status": "running",
        "parameters": spec.parameters,
        "points": len(points),
        "files": {"results": "results.csv", "journal": "results.partial.csv"},
    }
    description = check_or_write_spec(out, description)
    store = ResultStore(out, spec.parameters)
    resumed = store.load(points)
    pending = [Task(base, p, stability_samples) for p in points if not store.done(p.index)]
    bar = Progress(len(points), resumed, enabled=progress)
    result = SweepResult(out, resumed=resumed)

    def record(row: dict) -> None:
        store.append(row)
        result.ran += 1
        bar.step()
        if on_row is not None:
            on_row(row)

    status = "interrupted"
    try:
        store.open()
        execute(pending, workers=workers, dask=dask, on_row=record)
        status = "complete"
    finally:
        with deferred():  # a second Ctrl-C does not cut the closing writes
            bar.close()
            store.close()
            description["status"] = status
            description["done"] = len(store.rows)
            if status == "complete":
                store.finish()
            write_spec(out, description)
    result.rows = store.sorted_rows()
    if plot:
        from stack.sweep.plots import plot_sweep

        name = base.controller or DEFAULT_CONTROLLER.get(base.space, "")
        result.plots = plot_sweep(result.rows, spec.parameters, out, mode=spec.mode,
                                  metric=metric, gain_units=law(name).flag_units)
    return result
