"""The sweep's files: ``results.csv`` (rows), ``results.partial.csv`` (the journal) and
``sweep.json`` (the definition), with resuming.

``results.partial.csv`` gets one row per finished point, appended and flushed (and fsync'ed) as
it finishes, in completion order: an interrupted sweep keeps every finished point. At the end
the rows are written sorted by point index to ``results.csv`` (atomically: a temporary file
renamed) and the journal is removed. Re-running the same sweep into the same folder reads both
files, drops a torn last line, and runs only the points not yet recorded (matched on the point
index *and* its parameter values).

Columns: ``point``, one per swept parameter (named as in ``--grid``/``--random``), ``seed``,
the metrics with the names of summary.json (:data:`METRICS`), ``linear_stable``,
``max_real_eig`` and ``error``. Floats are written with ``repr`` (shortest exact round trip),
booleans as ``True``/``False``, NaN as ``nan``; an empty cell means "not applicable" (task_*
without a task space, every metric of a point that raised, the stability columns when the
analysis is off).
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

from stack.output.atomic import atomic_path, write_text
from stack.output.interrupts import deferred

METRICS = (
    "joint_rms",
    "joint_max",
    "joint_final",
    "joint_steady_state",
    "task_rms",
    "task_max",
    "task_final",
    "task_steady_state",
    "settling_time",
    "effort",
    "saturated_time",
    "diverged",
)
STABILITY = ("linear_stable", "max_real_eig")
BOOLEAN = ("diverged", "linear_stable")
RESULTS, PARTIAL, SPEC = "results.csv", "results.partial.csv", "sweep.json"


def columns(parameters: list[str]) -> list[str]:
    return ["point", *parameters, "seed", *METRICS, *STABILITY, "error"]


def format_cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    return " ".join(str(value).split())  # one line


def parse_cell(name: str, text: str):
    if text == "":
        return None
    if name == "error":
        return text
    if name in BOOLEAN:
        return text == "True"
    if name in ("point", "seed"):
        return int(text)
    return float(text)


def parse_row(row: dict) -> dict:
    return {k: parse_cell(k, v) for k, v in row.items()}


def read_rows(path: Path, names: list[str]) -> list[dict]:
    """The well-formed rows of a results file with exactly the columns ``names``; a file that
    is not CSV text (binary, NUL bytes) is InvalidArgument naming it."""
    if not path.is_file():
        return []
    try:
        return _read_rows(path, names)
    except (UnicodeDecodeError, csv.Error) as exc:
        from stack.errors import InvalidArgument

        raise InvalidArgument(
            f"{path} is not a results file ({_what_is_wrong(exc)}); use another --out, or "
            "remove the file to run its points again"
        ) from None


def _what_is_wrong(exc: Exception) -> str:
    return "not UTF-8 text" if isinstance(exc, UnicodeDecodeError) else f"not CSV: {exc}"


def _read_rows(path: Path, names: list[str]) -> list[dict]:
    rows = []
    with path.open(newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            return []
        if header != names:
            from stack.errors import InvalidArgument

            raise InvalidArgument(
                f"{path} has columns {','.join(header)[:200]}, expected {','.join(names)}: it "
                "belongs to a different sweep; use another --out"
            )
        for cells in reader:
            if len(cells) != len(names):
                continue  # a line torn by an interruption
            try:
                rows.append(parse_row(dict(zip(names, cells))))
            except ValueError:
                continue
    return rows


def _atomic_write(path: Path, names: list[str], rows: list[dict]) -> None:
    with atomic_path(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(names)
        for row in rows:
            writer.writerow([format_cell(row.get(n)) for n in names])
        fh.flush()
        os.fsync(fh.fileno())


def same_values(row: dict, values: dict) -> bool:
    return all(row.get(k) == v for k, v in values.items())


class ResultStore:
    """The rows of one sweep folder: done points, the journal, the final table."""

    def __init__(self, directory: Path, parameters: list[str]):
        self.dir = Path(directory)
        self.names = columns(parameters)
        self.parameters = list(parameters)
        self.rows: dict[int, dict] = {}
        self._fh = None
        self._writer = None

    # ---------------------------------------------------------------- resume
    def load(self, points) -> int:
        """Read the rows already recorded; returns how many match ``points``.

        A recorded row whose index exists but whose parameter values differ means the folder
        holds another sweep: InvalidArgument.
        """
        from stack.errors import InvalidArgument

        by_index = {p.index: p for p in points}
        found = read_rows(self.dir / RESULTS, self.names) + read_rows(
            self.dir / PARTIAL, self.names
        )
        for row in found:
            point = by_index.get(row["point"])
            if point is None or not same_values(row, point.values):
                raise InvalidArgument(
                    f"{self.dir} holds a row (point {row['point']}) that is not a point of this "
                    "sweep; use another --out"
                )
            self.rows[row["point"]] = row
        # rewrite the journal with the good rows only (no torn line to append after)
        _atomic_write(self.dir / PARTIAL, self.names, self.sorted_rows())
        return len(self.rows)

    def done(self, index: int) -> bool:
        return index in self.rows

    # ---------------------------------------------------------------- journal
    def open(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        path = self.dir / PARTIAL
        fresh = not path.exists() or path.stat().st_size == 0
        self._fh = path.open("a", newline="")
        self._writer = csv.writer(self._fh, lineterminator="\n")
        if fresh:
            self._writer.writerow(self.names)
            self._flush()

    def _flush(self) -> None:
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def append(self, row: dict) -> None:
        """Record a finished point now (journal line flushed to disk)."""
        if self._fh is None:
            self.open()
        cells = [format_cell(row.get(n)) for n in self.names]
        # the line on disk and the count in memory change together: a signal waits for both
        with deferred():
            self._writer.writerow(cells)
            self._flush()
            # the in-memory row as it reads back from the file (exact round trip)
            self.rows[row["point"]] = parse_row(dict(zip(self.names, cells)))

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = self._writer = None

    # ---------------------------------------------------------------- final
    def sorted_rows(self) -> list[dict]:
        return [self.rows[i] for i in sorted(self.rows)]

    def finish(self) -> Path:
        """Write results.csv sorted by point index, then drop the journal."""
        self.close()
        path = self.dir / RESULTS
        _atomic_write(path, self.names, self.sorted_rows())
        partial = self.dir / PARTIAL
        if partial.exists():
            partial.unlink()
        return path


def read_results(path: str | Path) -> list[dict]:
    """The typed rows of a ``results.csv`` (any parameters), for plots and analysis."""
    with Path(path).open(newline="") as fh:
        return [parse_row(row) for row in csv.DictReader(fh)]


# ---------------------------------------------------------------- sweep.json
def _normal(obj):
    from stack.output.log import _jsonable

    return json.loads(json.dumps(_jsonable(obj)))


def check_or_write_spec(directory: Path, description: dict) -> dict:
    """Write ``sweep.json``, or check an existing one describes the same sweep.

    ``description["identity"]`` is what must match (the scenario and the sweep's definition);
    everything else (command line, backend, workers, status) is informational and rewritten.
    """
    from stack.errors import InvalidArgument

    directory = Path(directory)
    path = directory / SPEC
    description = _normal(description)
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except ValueError:  # (JSONDecodeError, UnicodeDecodeError)
            raise InvalidArgument(f"{path} is not valid JSON; use another --out") from None
        if not isinstance(old, dict):
            raise InvalidArgument(f"{path} is not a sweep's description; use another --out")
        old_id, new_id = old.get("identity"), description["identity"]
        if old_id != new_id:
            keys = _differences(old_id or {}, new_id)
            raise InvalidArgument(
                f"{directory} holds a different sweep (sweep.json differs in "
                f"{', '.join(keys[:6]) or 'its definition'}); use another --out or remove it"
            )
    elif (directory / RESULTS).exists() or (directory / PARTIAL).exists():
        raise InvalidArgument(f"{directory} has results but no sweep.json; use another --out")
    write_spec(directory, description)
    return description


def write_spec(directory: Path, description: dict) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    write_text(directory / SPEC, json.dumps(_normal(description), indent=2) + "\n")


def _differences(a, b, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b), key=str):
            out += _differences(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    if a != b and not (_isnan(a) and _isnan(b)):
        return [prefix.rstrip(".")]
    return []


def _isnan(x) -> bool:
    return isinstance(x, float) and math.isnan(x)
