"""The mpc law's record: one row per control step, and summary.json's ``solver`` block.

Per step (log.npz): ``mpc_solved`` (1 a solve, 0 the plan's feedback), ``mpc_step_us`` [µs]
(the whole step), and of the step's solve (NaN, or 0 iterations, on a feedback step):
``mpc_solve_us`` [µs] (the solver's ``solve`` call), ``mpc_iterations``, ``mpc_cost`` (the
plan's cost), ``mpc_stop`` (the solver's stopping criterion: Box-FDDP's expected
improvement, CSQP's KKT residual), ``mpc_violation``: the plan's largest breach of a
constraint (CSQP: its constraint norm; Box-FDDP: how far its controls leave ±τ_max [N·m],
0 by construction), and ``mpc_step_length`` [-]: the step its last iteration's line search
ended at (the solver's ``stepLength``: 1 the full step, Box-FDDP's smallest 2⁻⁹; a search
that takes none of its trials also ends at its last).
"""

from __future__ import annotations

import numpy as np

NAMES = {"fddp": "Box-FDDP (crocoddyl)", "ddp": "Box-DDP (crocoddyl)",
         "csqp": "CSQP (mim-solvers)"}
COLUMNS = ("mpc_solved", "mpc_step_us", "mpc_solve_us", "mpc_iterations", "mpc_cost",
           "mpc_stop", "mpc_violation", "mpc_step_length")
# a step without a solve (the plan's feedback): its solve columns, 0 iterations, the rest NaN
NO_SOLVE = (np.nan, 0.0, *([np.nan] * (len(COLUMNS) - 4)))


class SolverRecord:
    """The rows of a run (see the module docstring); ``solver`` names the solver."""

    def __init__(self, solver: str):
        self.solver = solver
        self.rows: list[list[float]] = []
        self._pending: list[float] | None = None

    def solve(self, solve_us: float, solver, us: np.ndarray, tau_max: np.ndarray) -> None:
        """The solve of the current step (before :meth:`step_us` closes the row)."""
        excess = float(max(0.0, (np.abs(us) - tau_max).max())) if us.size else 0.0
        self.solved(solve_us, solver, solver.iter, solver.cost, solver.stop, excess,
                    solver.stepLength)

    def solved(self, solve_us: float, solver, iterations, cost, stop, excess,
               step_length) -> None:
        """:meth:`solve` from its figures (the compiled solve's): ``excess`` [N·m] how far
        the plan's controls leave ±τ_max, Box-FDDP's violation; CSQP's own constraint norm
        and KKT residual are read from ``solver``."""
        if self.solver == "csqp":
            violation, stop = float(solver.constraint_norm), float(solver.KKT)
        else:
            violation, stop = float(excess), float(stop)
        self._pending = [solve_us, float(iterations), float(cost), stop, violation,
                         float(step_length)]

    def step_us(self, solved: bool, step_us: float) -> None:
        pending = self._pending if solved else NO_SOLVE
        if pending is None:  # (a solve that raised: its row is kept by solve())
            pending = NO_SOLVE
        self.rows.append([float(solved), step_us, *pending])
        self._pending = None

    def arrays(self) -> dict[str, np.ndarray]:
        rows = list(self.rows)
        if self._pending is not None:  # the failed solve of the step that raised
            rows.append([1.0, np.nan, *self._pending])
        table = np.array(rows, dtype=float).reshape(-1, len(COLUMNS))
        out = {name: table[:, i] for i, name in enumerate(COLUMNS)}
        out["mpc_solved"] = out["mpc_solved"].astype(np.int8)
        out["mpc_iterations"] = out["mpc_iterations"].astype(np.int32)
        return out

    def summary(self, **settings) -> dict:
        d = self.arrays()
        solved = d["mpc_solved"] == 1
        out = {"law": "mpc", "solver": NAMES[self.solver],
               **settings, "steps": int(len(solved)), "solves": int(solved.sum())}
        if not solved.any():
            return out

        def stats(values):
            values = values[np.isfinite(values)]
            if not len(values):
                return None
            return {"mean": float(values.mean()), "median": float(np.median(values)),
                    "max": float(values.max())}

        out.update({
            "solve_us": stats(d["mpc_solve_us"][solved]),
            "step_us": stats(d["mpc_step_us"]),
            "iterations": {"mean": float(d["mpc_iterations"][solved].mean()),
                           "max": int(d["mpc_iterations"][solved].max())},
            "cost": stats(d["mpc_cost"][solved]),
            "stop": stats(d["mpc_stop"][solved]),
            "violation_max": float(np.nanmax(d["mpc_violation"][solved])),
            "full_steps": float(np.mean(d["mpc_step_length"][solved] == 1.0)),
        })
        return out
