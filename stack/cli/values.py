"""The values the command line's flags take, parsed: numbers and lists, waypoints,
trajectory parameters, friction and model mismatch. Mistakes raise
:class:`~stack.errors.InvalidArgument` naming the text."""

from __future__ import annotations

from pathlib import Path

from stack.errors import InvalidArgument


def parse_numbers(text: str) -> float | list[float]:
    """'4' → 4.0; '4,8' or '4 8' → [4.0, 8.0]; raises InvalidArgument naming the text."""
    parts = [p for p in text.replace(",", " ").split() if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InvalidArgument(
            f"malformed number(s) {text!r}: give a value or a comma list"
        ) from None
    if not values:
        raise InvalidArgument("empty number list")
    return values[0] if len(values) == 1 else values


MAX_WAYPOINTS = 10_000  # a path of more is refused (a task path's IK costs ~2 ms a waypoint)


def parse_waypoints(text: str) -> list[list[float]]:
    """'0,1;2,3' → [[0, 1], [2, 3]]; a CSV file's rows likewise (one waypoint a row, blank
    lines skipped). A malformed row is named by its number; more than :data:`MAX_WAYPOINTS`
    rows are refused before they are parsed (a file is read only that far)."""
    path = Path(text)
    try:
        is_file = ";" not in text and path.is_file()
    except OSError:  # (a name too long for a file: a list of numbers)
        is_file = False
    if is_file:
        rows = []
        try:
            with path.open(encoding="utf-8") as f:
                for line in f:
                    if line.strip():
                        rows.append(line)
                        if len(rows) > MAX_WAYPOINTS:
                            break
        except (OSError, UnicodeDecodeError) as exc:
            raise InvalidArgument(f"--waypoints: cannot read {text!r}: {exc}") from None
    else:
        rows = [row for row in text.split(";") if row.strip()]
    if len(rows) > MAX_WAYPOINTS:
        raise InvalidArgument(f"--waypoints: more than {MAX_WAYPOINTS} waypoints; give at most "
                              f"{MAX_WAYPOINTS} (thin a recorded path first)")
    out = []
    for i, row in enumerate(rows, start=1):
        try:
            values = parse_numbers(row)
        except InvalidArgument as exc:
            raise InvalidArgument(f"--waypoints: waypoint {i}: {exc}") from None
        out.append([values] if isinstance(values, float) else values)
    return out


def parse_param(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise InvalidArgument(f"--param takes KEY=VALUE, got {text!r}")
    return key.strip(), parse_numbers(value)


def parse_friction(values: list[str]):
    """--friction's values: "urdf", or (B, C) (viscous [N·m·s/rad], Coulomb [N·m])."""
    if values == ["urdf"]:
        return "urdf"
    if len(values) == 2:
        return tuple(parse_numbers(x) for x in values)
    raise InvalidArgument(
        f"--friction takes two values B C (viscous [N·m·s/rad], Coulomb [N·m]) or "
        f"'urdf'; got {' '.join(values)!r}"
    )


def parse_mismatch(values: list[str]) -> tuple:
    """--mismatch's values: (mass scale, or one per link; payload [kg])."""
    scale, payload = parse_numbers(values[0]), parse_numbers(values[1])
    if isinstance(payload, list):
        raise InvalidArgument("the payload is one mass [kg]")
    return scale, payload
