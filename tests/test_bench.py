"""scripts/bench.py's tables read the registry: one latency row per law, on its backend.

No timing is asserted here (benchmarks print figures; tests never judge wall-clock time):
only that every row is there, measured and labelled with the backend that ran.
"""

import numpy as np

from stack.bench.rows import control_latency, format_tables
from stack.controllers import LAWS, kernels


def test_one_latency_row_per_registered_law_on_its_backend():
    rows = control_latency(arms=("two_link",), number=3)
    assert [r["controller"] for r in rows] == list(LAWS)
    built = kernels.EXTENSION is not None
    for r in rows:
        spec = LAWS[r["controller"]]
        assert r["backend"] == ("compiled" if spec.kernel and built else "python")
        for key in ("floor_us", "ours_us", "python_us"):  # every built-in law has a floor
            assert np.isfinite(r[key]) and r[key] > 0, (r["controller"], key)
    table = format_tables({"machine": {}, "control_latency": rows, "closed_loop": [],
                           "memory": {}, "batched": [], "growth_nv": []})
    for name, spec in LAWS.items():
        line = next(line for line in table.splitlines() if f" {name} " in line)
        assert ("*" in line) == (spec.kernel and built), line
