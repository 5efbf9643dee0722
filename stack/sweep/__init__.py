"""Parameter sweeps: many rollouts of one scenario over gains, model mismatch, initial offsets
and dt, with a linear stability verdict beside each simulated outcome.

``scripts/sweep.py`` is the command line (see :mod:`stack.cli.sweep`); the library:

    from stack.scenario import Scenario
    from stack.sweep import SweepSpec, parse_grid, run_sweep
    spec = SweepSpec(grid=(parse_grid("kp=1:16:4"), parse_grid("kd=1:16:4")))
    result = run_sweep(Scenario(space="joint", duration=5), spec, "sweeps/ct", workers=4)
    result.rows        # one dict per point, as in results.csv

Modules: :mod:`~stack.sweep.grid` (specs → points), :mod:`~stack.sweep.execute` (one point's
rollout; local processes or Dask), :mod:`~stack.sweep.results` (files, resuming),
:mod:`~stack.sweep.stability` (linearisation), :mod:`~stack.sweep.plots` (map, sensitivity).
"""

from stack.sweep.core import SweepResult, run_sweep, validate
from stack.sweep.execute import Task, WorkersLost, evaluate
from stack.sweep.grid import (
    PARAMETERS,
    GridAxis,
    Point,
    RandomAxis,
    SweepSpec,
    apply_point,
    parse_grid,
    parse_random,
    point_seed,
)
from stack.sweep.results import METRICS, columns, read_results
from stack.sweep.stability import Linearisation, linearise

__all__ = [
    "METRICS",
    "PARAMETERS",
    "GridAxis",
    "Linearisation",
    "Point",
    "RandomAxis",
    "SweepResult",
    "SweepSpec",
    "Task",
    "WorkersLost",
    "apply_point",
    "columns",
    "evaluate",
    "linearise",
    "parse_grid",
    "parse_random",
    "point_seed",
    "read_results",
    "run_sweep",
    "validate",
]
