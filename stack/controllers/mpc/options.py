"""The mpc law's options: their defaults per arm and the one check of their values.

Defaults (:data:`DEFAULTS`, else :data:`GENERIC`): 25 knots of 10 ms (a 0.25 s horizon, as
in Kleff et al., ICRA 2021, on a 7-DOF arm) for the 3-D arms; the report's 2-link arms, at
its control period of 10 ms and with their slow sine and circle, 25 knots of 20 ms (0.5 s).
"""

from __future__ import annotations

import numbers

from stack.errors import InvalidArgument

SOLVERS = ("fddp", "ddp", "csqp")  # Box-FDDP, Box-DDP (crocoddyl), CSQP (mim-solvers)
GENERIC = (25, 0.01)  # (horizon [knots], knot_dt [s])
DEFAULTS = {"two_link": (25, 0.02), "two_link_report": (25, 0.02)}


def defaults_for(arm: str) -> tuple[int, float]:
    """(horizon, knot_dt [s]) of arm ``arm`` where the user gives none."""
    return DEFAULTS.get(str(arm), GENERIC)


def _whole(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


FILTERS = ("qp", "none")  # the one-step limit filter (filter.py), or none


def validate(horizon, knot_dt, solver, iters, every, dt: float | None = None,
             filter: str = "qp") -> None:
    """One line naming the valid values for a bad option (InvalidArgument): horizon and
    iters whole numbers ≥ 1, knot_dt > 0 [s], solver one of SOLVERS, every a whole number
    ≥ 1 whose periods (of ``dt`` [s], where given) fit in the horizon."""
    if not _whole(horizon) or horizon < 1:
        raise InvalidArgument(f"--horizon takes a whole number of knots ≥ 1, got {horizon!r}")
    if not isinstance(knot_dt, numbers.Real) or not knot_dt > 0 or knot_dt == float("inf"):
        raise InvalidArgument(f"--knot-dt takes a positive time [s], got {knot_dt!r}")
    if solver not in SOLVERS:
        raise InvalidArgument(f"unknown --mpc-solver {solver!r}; valid solvers: "
                              f"{', '.join(SOLVERS)}")
    if filter not in FILTERS:
        raise InvalidArgument(f"unknown --mpc-filter {filter!r}; valid: {', '.join(FILTERS)}")
    if not _whole(iters) or iters < 1:
        raise InvalidArgument(f"--mpc-iters takes a whole number ≥ 1, got {iters!r}")
    if not _whole(every) or every < 1:
        raise InvalidArgument(f"--mpc-every takes a whole number ≥ 1, got {every!r}")
    if every > horizon:
        raise InvalidArgument(f"--mpc-every {every} is larger than the horizon of {horizon} "
                              f"knots: give 1 … {horizon}")
    if dt is not None and every * dt > horizon * knot_dt + 1e-12:
        most = int(horizon * knot_dt / dt + 1e-9)
        raise InvalidArgument(
            f"--mpc-every {every}: {every} control periods of {dt:g} s outlast the plan "
            f"({horizon} knots of {knot_dt:g} s); give 1 … {max(1, most)}")


SCENARIO_FIELDS = {"horizon": "--horizon", "knot_dt": "--knot-dt", "mpc_solver": "--mpc-solver",
                   "mpc_iters": "--mpc-iters", "mpc_every": "--mpc-every",
                  "mpc_filter": "--mpc-filter"}


def scenario_options(scenario, takes_them: bool, controller: str, dt: float) -> dict:
    """The constructor options of the mpc law from a Scenario's fields (None: the defaults),
    checked; {} for another law, which given any of them is an error naming them."""
    given = [flag for name, flag in SCENARIO_FIELDS.items()
             if getattr(scenario, name) is not None]
    if not takes_them:
        if given:
            raise InvalidArgument(f"{', '.join(given)}: options of the mpc law, which "
                                  f"controller {controller!r} does not take; give "
                                  "--controller mpc")
        return {}
    options = {"space": scenario.space, "horizon": scenario.horizon,
               "knot_dt": scenario.knot_dt, "solver": scenario.mpc_solver,
               "iters": scenario.mpc_iters, "every": scenario.mpc_every,
               "filter": scenario.mpc_filter}
    options = {k: v for k, v in options.items() if v is not None}
    horizon, knot_dt = defaults_for(scenario.robot)
    validate(options.get("horizon", horizon), options.get("knot_dt", knot_dt),
             options.get("solver", "fddp"), options.get("iters", 1), options.get("every", 1),
             dt, options.get("filter", "qp"))
    return options
