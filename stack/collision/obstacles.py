"""World obstacles: ``--obstacle`` specifications and ``--scene`` files → coal shapes placed in
the world frame.

``--obstacle`` (repeatable), lengths [m], angles [rad]:

- ``sphere:X,Y,Z,R``: centre (X, Y, Z), radius R;
- ``box:X,Y,Z,SX,SY,SZ[,ROLL,PITCH,YAW]``: centre, full side lengths along its axes, and an
  optional orientation (roll-pitch-yaw: R = Rz(yaw)·Ry(pitch)·Rx(roll), as the URDF's rpy);
- ``capsule:X,Y,Z,R,L[,ROLL,PITCH,YAW]``: centre, radius, length L of its cylindrical part
  (along its local z; the whole capsule is L + 2R long), optional orientation.

``--scene FILE``: a JSON object ``{"obstacles": [...]}``, each entry ``{"shape": "sphere" |
"box" | "capsule", "position": [X, Y, Z], "radius": R | "size": [SX, SY, SZ], "length": L,
"rpy": [ROLL, PITCH, YAW] (optional), "name": "..." (optional)}``; docs/obstacles.md has an
example. Every size must be finite and positive; a mistake raises InvalidArgument in one line
that names the valid forms.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from stack.errors import InvalidArgument

FORMS = ("sphere:X,Y,Z,R, box:X,Y,Z,SX,SY,SZ[,ROLL,PITCH,YAW] or "
         "capsule:X,Y,Z,R,L[,ROLL,PITCH,YAW] (lengths [m], angles [rad])")
SIZES = {"sphere": ("radius",), "box": ("sx", "sy", "sz"), "capsule": ("radius", "length")}
SCENE_KEYS = {"sphere": {"shape", "position", "radius", "name"},
              "box": {"shape", "position", "size", "rpy", "name"},
              "capsule": {"shape", "position", "radius", "length", "rpy", "name"}}
SCENE_FORM = ('{"obstacles": [{"shape": "sphere", "position": [X, Y, Z], "radius": R}, '
              '{"shape": "box", "position": [...], "size": [SX, SY, SZ], "rpy": [...]}, '
              '{"shape": "capsule", "position": [...], "radius": R, "length": L, "rpy": [...]}]}')


@dataclass(frozen=True)
class Obstacle:
    """A world obstacle: ``shape`` (sphere, box, capsule), ``size`` (its SIZES [m]),
    ``position`` [m] and ``rpy`` [rad] of its centre in the world frame, and its ``name``."""

    shape: str
    size: tuple[float, ...]
    position: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = ""

    def geometry(self):
        """The coal shape, centred on its own frame."""
        import coal  # (here: coal's import costs 70 ms, and the command line reads FORMS)

        if self.shape == "sphere":
            return coal.Sphere(self.size[0])
        if self.shape == "box":
            return coal.Box(*self.size)
        return coal.Capsule(self.size[0], self.size[1])

    @property
    def placement(self) -> pin.SE3:
        """The shape's frame in the world."""
        return pin.SE3(pin.rpy.rpyToMatrix(*self.rpy), np.array(self.position))

    def as_dict(self) -> dict:
        """The scene-file form (summary.json's settings)."""
        out = {"name": self.name, "shape": self.shape, "position": list(self.position)}
        if self.shape == "box":
            out["size"] = list(self.size)
        else:
            out["radius"] = self.size[0]
        if self.shape == "capsule":
            out["length"] = self.size[1]
        if self.shape != "sphere":
            out["rpy"] = list(self.rpy)
        return out


def _check(shape: str, size, position, rpy, what: str) -> None:
    values = [*size, *position, *rpy]
    if not all(math.isfinite(v) for v in values):
        raise InvalidArgument(f"{what}: every number must be finite; give {FORMS}")
    if any(s <= 0 for s in size):
        names = ", ".join(SIZES[shape])
        raise InvalidArgument(f"{what}: the {shape}'s {names} must be positive [m]; give {FORMS}")


def parse_obstacle(text: str, index: int = 1) -> Obstacle:
    """One ``--obstacle`` value → an Obstacle named ``SHAPE_INDEX`` (e.g. ``sphere_1``)."""
    what = f"--obstacle {text!r}"
    shape, sep, rest = str(text).strip().partition(":")
    shape = shape.strip().lower()
    if not sep or shape not in SIZES:
        raise InvalidArgument(f"{what}: unknown shape {shape!r}; give {FORMS}")
    try:
        numbers = [float(v) for v in rest.split(",")]
    except ValueError:
        raise InvalidArgument(f"{what}: the values are not numbers; give {FORMS}") from None
    n = 3 + len(SIZES[shape])
    counts = (n,) if shape == "sphere" else (n, n + 3)
    if len(numbers) not in counts:
        raise InvalidArgument(
            f"{what}: a {shape} takes {' or '.join(map(str, counts))} numbers, got "
            f"{len(numbers)}; give {FORMS}")
    position, size = tuple(numbers[:3]), tuple(numbers[3:n])
    rpy = tuple(numbers[n:]) if len(numbers) > n else (0.0, 0.0, 0.0)
    _check(shape, size, position, rpy, what)
    return Obstacle(shape, size, position, rpy, f"{shape}_{index}")


def _numbers(entry: dict, key: str, count: int | None, what: str) -> tuple[float, ...]:
    value = entry[key]
    values = value if isinstance(value, list) else [value]
    if (count is None and isinstance(value, list)) or (count is not None and (
            not isinstance(value, list) or len(value) != count)) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        want = "a number" if count is None else f"a list of {count} numbers"
        raise InvalidArgument(f"{what}: {key!r} must be {want}; a scene is {SCENE_FORM}")
    return tuple(float(v) for v in values)


def parse_scene_entry(entry, index: int, where: str) -> Obstacle:
    """One entry of a scene file's ``obstacles`` list."""
    what = f"{where}: obstacle {index}"
    if not isinstance(entry, dict) or entry.get("shape") not in SCENE_KEYS:
        shape = entry.get("shape") if isinstance(entry, dict) else entry
        raise InvalidArgument(f"{what}: unknown shape {shape!r}; a scene is {SCENE_FORM}")
    shape = entry["shape"]
    allowed = SCENE_KEYS[shape]
    unknown = sorted(set(entry) - allowed)
    required = allowed - {"rpy", "name"}
    missing = sorted(required - set(entry))
    if unknown or missing:
        said = (f"unknown keys {unknown}" if unknown else f"missing keys {missing}")
        raise InvalidArgument(f"{what} ({shape}): {said}; a {shape} takes "
                              f"{sorted(allowed)}; a scene is {SCENE_FORM}")
    position = _numbers(entry, "position", 3, what)
    rpy = _numbers(entry, "rpy", 3, what) if "rpy" in entry else (0.0, 0.0, 0.0)
    if shape == "box":
        size = _numbers(entry, "size", 3, what)
    else:
        size = _numbers(entry, "radius", None, what)
        if shape == "capsule":
            size += _numbers(entry, "length", None, what)
    _check(shape, size, position, rpy, what)
    name = entry.get("name", f"{shape}_{index}")
    if not isinstance(name, str) or not name:
        raise InvalidArgument(f"{what}: 'name' must be a non-empty string")
    return Obstacle(shape, size, position, rpy, name)


def load_scene(path: str | Path, first_index: int = 1) -> list[Obstacle]:
    """The obstacles of a scene file (the module docstring's format)."""
    where = f"--scene {str(path)!r}"
    try:
        text = Path(path).expanduser().read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidArgument(f"{where}: cannot be read ({exc.__class__.__name__}: "
                              f"{getattr(exc, 'strerror', None) or exc}); give a JSON file "
                              f"{SCENE_FORM}") from None
    try:
        scene = json.loads(text, parse_constant=_no_constant)
    except (json.JSONDecodeError, ValueError) as exc:
        raise InvalidArgument(f"{where} is not JSON ({exc}); a scene is {SCENE_FORM}") from None
    if not isinstance(scene, dict) or set(scene) != {"obstacles"} or not isinstance(
            scene["obstacles"], list):
        raise InvalidArgument(f"{where}: a scene is one object with one key, 'obstacles', a "
                              f"list: {SCENE_FORM}")
    return [parse_scene_entry(e, i, where)
            for i, e in enumerate(scene["obstacles"], start=first_index)]


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number a scene takes")


def obstacles_of(specs=(), scene: str | Path | None = None) -> list[Obstacle]:
    """The ``--obstacle`` values (strings or Obstacles) then the scene's, numbered in order;
    names must be distinct."""
    out = [s if isinstance(s, Obstacle) else parse_obstacle(s, i)
           for i, s in enumerate(specs, start=1)]
    if scene is not None:
        out += load_scene(scene, first_index=len(out) + 1)
    names = [o.name for o in out]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InvalidArgument(f"obstacle names must be distinct: {', '.join(twice)} given twice")
    return out
