"""How much memory a run will take, estimated before anything is allocated, and the guard that
refuses a run that would not fit.

A run holds its reference at every step (``t``, ``q``, ``v``, ``a`` and, with a task space,
``x``, ``ẋ``, ``ẍ``: 1 + nq + 2·nv + 3·m columns) and its log at every ``log_every``-th step
(``q``, ``v``, ``τ``, ``τ_cmd`` and ``x``: nq + 3·nv + m columns), 8 bytes a value. Sampling
the reference (inverse kinematics) and writing the log (its CSV table, the metrics' error
arrays) take transient copies: :data:`REFERENCE_COPIES` and :data:`LOG_COPIES`, measured on the
2-DOF arm, UR5 and Panda in both spaces (tracemalloc peaks of 210 to 870 B a step, which the
estimate exceeds by 1.1 to 2.2 times).
"""

from __future__ import annotations

import math

from stack._memory import SHARE, available_bytes, size
from stack.errors import InvalidArgument

REFERENCE_COPIES = 5
LOG_COPIES = 3
VALUE_BYTES = 8


def run_bytes(steps: int, nq: int, nv: int, m: int, log_every: int = 1) -> tuple[float, float]:
    """(reference, log) bytes of a run of ``steps`` steps, ``m`` task coordinates (0: none)."""
    reference = REFERENCE_COPIES * (1 + nq + 2 * nv + 3 * m)
    log = LOG_COPIES * (nq + 3 * nv + m)
    kept = math.ceil(steps / log_every) + 1
    return VALUE_BYTES * reference * steps, VALUE_BYTES * log * kept


def check_run_fits(steps: int, nq: int, nv: int, m: int, log_every: int = 1) -> None:
    """Raise InvalidArgument naming the figure and the way out when the run's estimated memory
    is above :data:`~stack._memory.SHARE` of what is available (unknown: no check)."""
    reference, log = run_bytes(steps, nq, nv, m, log_every)
    available = available_bytes()
    if available is None or reference + log <= SHARE * available:
        return
    budget = SHARE * available
    per_kept = log / (math.ceil(steps / log_every) + 1)  # the log's bytes per row kept
    if reference + 2 * per_kept < budget:  # (a log of the first and last rows fits)
        every = max(log_every + 1, math.ceil(steps * per_kept / (budget - reference)))
        while sum(run_bytes(steps, nq, nv, m, every)) > budget:
            every += 1
        way_out = (f"keep every N-th step with --log-every {every} or more, or shorten "
                   "--duration or enlarge --dt")
    else:
        way_out = "shorten --duration or enlarge --dt (the reference is sampled at every step)"
    raise InvalidArgument(
        f"a run of {steps:,} steps needs about {size(reference + log)} of memory (reference "
        f"{size(reference)}, log {size(log)}), more than {SHARE:.0%} of the "
        f"{size(available)} available: {way_out}"
    )
