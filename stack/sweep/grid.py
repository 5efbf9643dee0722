"""Sweep specifications (``--grid``, ``--random``) and the points they expand to.

``--grid NAME=START:STOP:COUNT``  COUNT evenly spaced values from START to STOP inclusive
                                  (``numpy.linspace``); several ``--grid`` flags give their
                                  product, the last flag varying fastest.
``--random NAME=LOW:HIGH``        uniform samples in [LOW, HIGH); ``samples`` points, all drawn
                                  up front from ``numpy.random.default_rng(seed)`` as one
                                  (samples, n_params) array, so a point's values depend only on
                                  the seed and its index.

Point ``i``'s own seed is :func:`point_seed` (seed, i): recorded in its row and given to its
scenario (``Scenario.seed``), the same whatever the backend or worker count.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from stack.controllers.registry import GAIN_FLAGS
from stack.errors import InvalidArgument, UnknownName
from stack.scenario import Scenario

MAX_POINTS = 100_000  # points a sweep may have unless raised (--max-points)
GAINS = GAIN_FLAGS  # the generic gain flags: each law maps them to its own gains (registry)
_GAIN_HELP = {"kp": "proportional", "kd": "derivative", "ki": "integral"}
# the scenario fields a point sets directly (the friction ones set one half of a pair)
_FIELDS = (*GAINS, "mass_scale", "payload", "q0_offset", "dt")

# name → what it sets (units), for --help and the docs
PARAMETERS: dict[str, str] = {
    **{g: f"{_GAIN_HELP.get(g, g)} gain, scalar (every axis) [the controller's units]"
       for g in GAINS},
    "mass_scale": "plant-only scale of every link's mass and inertia (the controller's model "
    "is unchanged) [-]",
    "payload": "plant-only point mass at the end effector [kg]",
    "friction_b": "plant-only viscous friction on every joint [N·m·s/rad]",
    "friction_c": "plant-only Coulomb friction on every joint [N·m]",
    "spring_k": "plant-only joint spring stiffness K on every joint, about --joint-spring's Q0 "
    "(0 without it) [N·m/rad]",
    "ripple_amplitude": "plant-only torque ripple amplitude A on every joint, of "
    "--torque-ripple's N (which it needs) [N·m]",
    "q0_offset": "offset added to every joint of the initial position [rad]",
    "dt": "control and integration step [s]",
}


@dataclass(frozen=True)
class GridAxis:
    name: str
    start: float
    stop: float
    count: int

    @property
    def values(self) -> list[float]:
        return [float(x) for x in np.linspace(self.start, self.stop, self.count)]


@dataclass(frozen=True)
class RandomAxis:
    name: str
    low: float
    high: float


@dataclass(frozen=True)
class Point:
    index: int
    values: dict  # parameter name → float, in the sweep's parameter order
    seed: int


def _check_name(name: str, flag: str) -> str:
    name = name.strip()
    if name not in PARAMETERS:
        raise UnknownName(f"{flag} parameter", name, PARAMETERS)
    return name


def _number(text: str, what: str, spec: str, flag: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InvalidArgument(f"{flag} {spec!r}: {what} {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise InvalidArgument(f"{flag} {spec!r}: {what} must be finite")
    return value


def parse_grid(spec: str) -> GridAxis:
    """``'kp=1:10:4'`` → GridAxis('kp', 1, 10, 4); raises InvalidArgument naming the problem."""
    form = "NAME=START:STOP:COUNT, e.g. kp=1:16:4"
    name, sep, rest = spec.partition("=")
    if not sep or not name.strip():
        raise InvalidArgument(f"--grid takes {form}; got {spec!r}")
    name = _check_name(name, "--grid")
    parts = rest.split(":")
    if len(parts) != 3:
        raise InvalidArgument(f"--grid {spec!r}: expected {form} (3 fields after '=')")
    start = _number(parts[0], "START", spec, "--grid")
    stop = _number(parts[1], "STOP", spec, "--grid")
    try:
        count = int(parts[2])
    except ValueError:
        raise InvalidArgument(
            f"--grid {spec!r}: COUNT {parts[2].strip()!r} must be a whole number ≥ 1"
        ) from None
    if count < 1:
        raise InvalidArgument(f"--grid {spec!r}: COUNT must be ≥ 1, got {count}")
    if count == 1 and start != stop:
        raise InvalidArgument(
            f"--grid {spec!r}: COUNT 1 needs START = STOP (one value), or give COUNT ≥ 2"
        )
    return GridAxis(name, start, stop, count)


def parse_random(spec: str) -> RandomAxis:
    """``'kd=0.5:20'`` → RandomAxis('kd', 0.5, 20)."""
    form = "NAME=LOW:HIGH, e.g. kd=0.5:20"
    name, sep, rest = spec.partition("=")
    if not sep or not name.strip():
        raise InvalidArgument(f"--random takes {form}; got {spec!r}")
    name = _check_name(name, "--random")
    parts = rest.split(":")
    if len(parts) != 2:
        raise InvalidArgument(f"--random {spec!r}: expected {form} (2 fields after '=')")
    low = _number(parts[0], "LOW", spec, "--random")
    high = _number(parts[1], "HIGH", spec, "--random")
    if not low < high:
        raise InvalidArgument(f"--random {spec!r}: LOW must be below HIGH")
    return RandomAxis(name, low, high)


def point_seed(seed: int, index: int) -> int:
    """Point ``index``'s seed: a 32-bit integer drawn from SeedSequence([seed, index])."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


@dataclass(frozen=True)
class SweepSpec:
    """A sweep's definition: what is varied and how (the points follow from it exactly)."""

    grid: tuple = ()  # GridAxis, in flag order
    random: tuple = ()  # RandomAxis, in flag order
    samples: int = 0
    seed: int = 0
    max_points: int = MAX_POINTS  # a larger sweep is refused (counted, not expanded)

    def __post_init__(self):
        if not self.grid and not self.random:
            raise InvalidArgument(
                "give at least one --grid NAME=START:STOP:COUNT or --random NAME=LOW:HIGH; "
                f"NAME one of {', '.join(PARAMETERS)}"
            )
        if self.grid and self.random:
            raise InvalidArgument("give --grid or --random, not both")
        names = self.parameters
        duplicated = sorted({n for n in names if names.count(n) > 1})
        if duplicated:
            raise InvalidArgument(f"parameter {', '.join(duplicated)} is swept more than once")
        if self.random and self.samples < 1:
            raise InvalidArgument(f"--samples must be ≥ 1, got {self.samples}")
        if self.seed < 0:
            raise InvalidArgument(f"--seed must be ≥ 0, got {self.seed}")
        if self.size > self.max_points:
            raise InvalidArgument(
                f"the sweep has {self.size:,} points (one rollout each), above the limit of "
                f"{self.max_points:,}: use fewer values, or raise the limit with --max-points N"
            )

    @property
    def mode(self) -> str:
        return "grid" if self.grid else "random"

    @property
    def parameters(self) -> list[str]:
        return [a.name for a in (self.grid or self.random)]

    @property
    def size(self) -> int:
        return math.prod(a.count for a in self.grid) if self.grid else self.samples

    def points(self) -> list[Point]:
        names = self.parameters
        if self.grid:
            rows = itertools.product(*(a.values for a in self.grid))
        else:
            rng = np.random.default_rng(self.seed)
            low = np.array([a.low for a in self.random])
            high = np.array([a.high for a in self.random])
            rows = rng.uniform(low, high, size=(self.samples, len(names))).tolist()
        return [
            Point(i, dict(zip(names, (float(x) for x in row))), point_seed(self.seed, i))
            for i, row in enumerate(rows)
        ]

    def describe(self) -> dict:
        """The definition as JSON-ready data (sweep.json's ``sweep``)."""
        out: dict = {"mode": self.mode, "parameters": self.parameters, "points": self.size}
        if self.grid:
            out["grid"] = [
                {"name": a.name, "start": a.start, "stop": a.stop, "count": a.count}
                for a in self.grid
            ]
        else:
            out["random"] = [{"name": a.name, "low": a.low, "high": a.high} for a in self.random]
            out["samples"] = self.samples
        out["seed"] = self.seed
        return out


def apply_point(base: Scenario, values: dict, seed: int) -> Scenario:
    """``base`` with a point's swept values (and its seed) applied."""
    changes: dict = {"seed": seed}
    sets_friction = "friction_b" in values or "friction_c" in values
    if sets_friction and isinstance(base.friction, str):
        raise InvalidArgument(
            "a friction_b or friction_c grid sets the plant's friction: drop --friction "
            f"{base.friction} (or give --friction B C for the half it does not sweep)"
        )
    b, c = base.friction if sets_friction else (None, None)
    for name, value in values.items():
        if name in _FIELDS:
            changes[name] = value
        elif name == "friction_b":
            b = value
        elif name == "friction_c":
            c = value
    if sets_friction:
        changes["friction"] = (b, c)
    if "spring_k" in values:  # (one half of the pair, as friction)
        changes["joint_spring"] = (values["spring_k"], (base.joint_spring or (0, 0.0))[1])
    if "ripple_amplitude" in values:
        if base.torque_ripple is None:
            raise InvalidArgument("a ripple_amplitude grid sets the ripple's amplitude: give "
                                  "--torque-ripple A N for its N [1/rad]")
        changes["torque_ripple"] = (values["ripple_amplitude"], base.torque_ripple[1])
    return base.replace(**changes)
