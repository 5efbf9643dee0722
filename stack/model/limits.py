"""Joint limits as data, the acceleration bounds that keep them, and how far a run broke them.

:class:`JointLimits` holds the position, velocity and torque limits of a run: the URDF's
(``pin.Model``), overridden by the user's, the URDF's effort and velocity limits multiplied by
``limit_scale`` (position limits are never scaled: the start must stay inside them). A joint
without a limit has ±inf.

:func:`acceleration_bounds` turns the position and velocity limits into bounds on the joint
accelerations of the next control period, after A. Del Prete, "Joint Position and Velocity
Bounds in Discrete-Time Acceleration/Torque Control of Robot Manipulators", IEEE RA-L 3(1),
2018. With the acceleration a held over the period dt (q⁺ = q + dt v + ½ dt² a,
v⁺ = v + dt a), per joint:

* position: q stays inside [q_min, q_max] over the whole period, also where v changes sign
  within it (then the extremum q − v²/(2a) is inside the period, not at its end);
* velocity: |v⁺| ≤ v_max;
* viability: the next state can still stop before the position limit with a deceleration of
  at most a_max, v⁺ ≤ sqrt(2 a_max (q_max − q⁺)) (and its mirror at q_min), a quadratic
  inequality in a. a_max is the deceleration the arm is assumed to have for stopping
  (:data:`MAX_ACCELERATION` unless given); it is not imposed as a bound on a itself.

The bounds are the tightest of the three; where they conflict (a state that is not viable),
the position bound wins. :func:`limit_excess` measures a run against its limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stack._checks import as_vector
from stack.errors import InvalidArgument

MAX_ACCELERATION = 10.0  # a_max of the viability bounds unless given [rad/s² or m/s²]


@dataclass(frozen=True)
class JointLimits:
    """Position [rad or m], velocity [rad/s or m/s] and torque [N·m or N] limits, per joint
    (±inf: none), and the acceleration a_max the viability bounds assume [rad/s²]."""

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    tau_max: np.ndarray
    a_max: np.ndarray

    @classmethod
    def of(cls, robot, *, torque="urdf", velocity="urdf", scale: float = 1.0,
           a_max=MAX_ACCELERATION) -> JointLimits:
        """The limits of ``robot`` with the user's overrides: ``torque`` and ``velocity`` are
        ``"urdf"`` (the URDF's, times ``scale``), ``"none"`` or numbers (one, or one per
        joint). A position limit exists where the URDF gives a finite range (continuous
        joints and an nq ≠ nv model have none)."""
        scale = float(scale)
        if not (scale > 0 and np.isfinite(scale)):
            raise InvalidArgument(f"--limit-scale must be a positive number, got {scale:g}")
        nv = robot.nv
        model = robot.model
        if robot.nq == nv:
            lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
            free = ~(np.isfinite(lo) & np.isfinite(hi)) | (hi - lo > 1e10)
            lo[free], hi[free] = -np.inf, np.inf
        else:
            lo, hi = np.full(nv, -np.inf), np.full(nv, np.inf)
        urdf_tau = np.where(model.effortLimit > 0, model.effortLimit, np.inf)
        urdf_v = np.where(model.velocityLimit > 0, model.velocityLimit, np.inf)
        return cls(lo, hi, resolve_limit("velocity", velocity, urdf_v, scale, nv, "rad/s"),
                   resolve_limit("torque", torque, urdf_tau, scale, nv, "N·m"),
                   _positive("a_max", a_max, nv))

    def tightened(self, fraction: float) -> JointLimits:
        """The limits with ``fraction`` of each finite position range taken off both ends and
        of each velocity limit: a reserve for what a discrete-time bound cannot see (the
        plant's integration error within a period)."""
        span = np.where(np.isfinite(self.q_max - self.q_min), self.q_max - self.q_min, 0.0)
        return JointLimits(self.q_min + fraction * span, self.q_max - fraction * span,
                           self.v_max * (1.0 - fraction), self.tau_max, self.a_max)

    def outside(self, q: np.ndarray) -> np.ndarray:
        """The joints (indices) whose position is outside its limits."""
        return np.flatnonzero((q < self.q_min) | (q > self.q_max))


def _positive(name: str, value, nv: int) -> np.ndarray:
    out = np.full(nv, float(value)) if np.ndim(value) == 0 else as_vector(name, value, nv)
    if np.any(~(out > 0)):
        raise InvalidArgument(f"{name} must be positive, got {out}")
    return out.astype(float)


def resolve_limit(kind: str, value, urdf: np.ndarray, scale: float, nv: int, unit: str
                  ) -> np.ndarray:
    """One kind of limit from the user's choice: ``"urdf"`` (``urdf`` × ``scale``), ``"none"``
    or None (inf), or positive numbers [``unit``], one or one per joint."""
    if value is None or (isinstance(value, str) and value == "none"):
        return np.full(nv, np.inf)
    if isinstance(value, str):
        if value != "urdf":
            raise InvalidArgument(
                f"{kind} limit {value!r}: give 'urdf', 'none' or numbers [{unit}]"
            )
        return urdf * scale
    out = np.asarray(value, dtype=float)
    out = np.full(nv, float(out)) if out.ndim == 0 else as_vector(f"{kind} limit", out, nv)
    if np.any(~(out > 0)):
        raise InvalidArgument(f"{kind} limits must be positive [{unit}], got {out}")
    return out


def acceleration_bounds(q: np.ndarray, v: np.ndarray, dt: float, limits: JointLimits
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(a_lo, a_hi) [rad/s²]: the joint accelerations allowed over the next period of ``dt``
    [s] from the state (q, v) (module docstring); a_lo = a_hi where the bounds conflicted.
    A configuration q of another size than v (a model with nq ≠ nv: continuous joints) has
    no position limits (:meth:`JointLimits.of`): the velocity bounds alone."""
    q_min, q_max, v_max, a_max = limits.q_min, limits.q_max, limits.v_max, limits.a_max
    lo, hi = (-v_max - v) / dt, (v_max - v) / dt  # the velocity bounds
    if q.shape != v.shape:
        return lo, hi
    # a joint far from its position limits (reaching ±v_max within the period, it can still
    # stop before either limit with a_max) has position and viability bounds beyond its
    # velocity bounds: those alone bound it. Most steps have only such joints, whose bounds
    # then cost a few operations
    reach = 0.5 * dt * v
    room_hi = q_max - q - reach - 0.5 * dt * v_max
    room_lo = q - q_min + reach - 0.5 * dt * v_max
    brake = v_max * v_max / (2.0 * a_max)
    if (room_hi >= brake).all() and (room_lo >= brake).all():
        return lo, hi
    return exact_acceleration_bounds(q, v, dt, limits)


def exact_acceleration_bounds(q: np.ndarray, v: np.ndarray, dt: float, limits: JointLimits
                              ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`acceleration_bounds` with every bound computed for every joint (what it
    returns for joints near a limit; the tests hold its shortcut to this)."""
    q_min, q_max, v_max, a_max = limits.q_min, limits.q_max, limits.v_max, limits.a_max
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        stop = -v / dt  # the acceleration that stops the joint within the period
        # position at the end of the period
        hi_end = 2.0 * (q_max - q - dt * v) / (dt * dt)
        lo_end = 2.0 * (q_min - q - dt * v) / (dt * dt)
        # moving towards q_max (v > 0) and braking to a stop inside the period: the extremum
        # q + v²/(2|a|) must stay below q_max
        room_hi, room_lo = q_max - q, q - q_min
        hi_turn = np.where(room_hi > 0, -v * v / (2.0 * room_hi), 0.0)
        lo_turn = np.where(room_lo > 0, v * v / (2.0 * room_lo), 0.0)
        pos_hi = np.where((v > 0) & (hi_end <= stop), np.minimum(hi_turn, stop), hi_end)
        pos_lo = np.where((v < 0) & (lo_end >= stop), np.maximum(lo_turn, stop), lo_end)
        # velocity at the end of the period
        vel_hi, vel_lo = (v_max - v) / dt, (-v_max - v) / dt
        # viability: dt² a² + (2 dt v ± a_max dt²) a + v² ∓ 2 a_max (limit − q − dt v) ≤ 0
        dt2, q_next = dt * dt, q + dt * v
        b_hi = 2.0 * dt * v + a_max * dt2
        c_hi = v * v - 2.0 * a_max * (q_max - q_next)
        disc_hi = b_hi * b_hi - 4.0 * dt2 * c_hi
        via_hi = np.where(disc_hi >= 0, (-b_hi + np.sqrt(np.maximum(disc_hi, 0))) / (2 * dt2), stop)
        b_lo = 2.0 * dt * v - a_max * dt2
        c_lo = v * v - 2.0 * a_max * (q_next - q_min)
        disc_lo = b_lo * b_lo - 4.0 * dt2 * c_lo
        via_lo = np.where(disc_lo >= 0, (-b_lo - np.sqrt(np.maximum(disc_lo, 0))) / (2 * dt2), stop)
        via_hi = np.where(np.isfinite(q_max), np.maximum(via_hi, stop), np.inf)
        via_lo = np.where(np.isfinite(q_min), np.minimum(via_lo, stop), -np.inf)
        pos_hi = np.where(np.isfinite(q_max), pos_hi, np.inf)
        pos_lo = np.where(np.isfinite(q_min), pos_lo, -np.inf)
    hi = np.minimum.reduce([pos_hi, via_hi, vel_hi])
    lo = np.maximum.reduce([pos_lo, via_lo, vel_lo])
    conflict = hi < lo
    if np.any(conflict):  # a state that is not viable: the position bound wins
        upper = conflict & (hi == pos_hi)
        lo = np.where(upper, hi, lo)
        hi = np.where(conflict & ~upper, lo, hi)
    return lo, hi


def limit_excess(limits: JointLimits | None, dt: float, q: np.ndarray, v: np.ndarray,
                 tau_cmd: np.ndarray | None, names=None) -> dict:
    """summary.json's ``limits``: for position [rad], velocity [rad/s] and torque [N·m], the
    time [s] of the steps beyond a limit and the largest excess over it, on the rows given
    (the plant's state, the commanded torque; row k at t = k dt), and where a limit was left,
    which joint went farthest beyond it, when and by how much (:meth:`ExcessMeter.result`;
    ``names`` the joints', one per velocity). Accumulate blocks with :class:`ExcessMeter`."""
    meter = ExcessMeter(limits, dt, names)
    meter.add(q, v, tau_cmd)
    return meter.result()


class ExcessMeter:
    """Time beyond and largest excess over each kind of limit, summed over blocks of rows
    (row k of the run at t = k dt), and per joint where one left a limit."""

    KINDS = ("position", "velocity", "torque")

    def __init__(self, limits: JointLimits | None, dt: float, names=None):
        self.limits, self.dt, self.names = limits, dt, names
        self.steps = dict.fromkeys(self.KINDS, 0)
        self.peak = dict.fromkeys(self.KINDS, 0.0)
        self.joints: dict = {}  # kind → per joint: steps beyond, largest excess, first row
        self.rows = 0

    def _add(self, kind: str, excess: np.ndarray) -> None:
        if excess.size == 0:
            return
        excess = np.where(np.isfinite(excess), excess, 0.0)
        worst = np.max(excess, axis=1)
        self.steps[kind] += int(np.count_nonzero(worst > 0))
        self.peak[kind] = max(self.peak[kind], float(worst.max(initial=0.0)))
        over = excess > 0
        if not over.any():
            return
        n = excess.shape[1]
        steps, peak, first = self.joints.setdefault(
            kind, (np.zeros(n, dtype=int), np.zeros(n), np.full(n, -1)))
        steps += np.count_nonzero(over, axis=0)
        np.maximum(peak, excess.max(axis=0), out=peak)
        new = over.any(axis=0) & (first < 0)
        first[new] = self.rows + np.argmax(over, axis=0)[new]

    def add(self, q: np.ndarray, v: np.ndarray, tau_cmd: np.ndarray | None) -> None:
        lim = self.limits
        if lim is None:
            return
        with np.errstate(invalid="ignore"):
            if q.shape[1] == lim.q_min.shape[0]:
                self._add("position", np.maximum(q - lim.q_max, lim.q_min - q))
            self._add("velocity", np.abs(v) - lim.v_max)
            if tau_cmd is not None:
                self._add("torque", np.abs(tau_cmd) - lim.tau_max)
        self.rows += len(v)

    def _name(self, j: int) -> str:
        return str(self.names[j]) if self.names is not None and j < len(self.names) \
            else f"joint {j + 1}"

    def result(self) -> dict:
        """Per kind ``time_beyond`` [s] and ``max_excess``; where a limit was left, also
        ``worst``: the joint that went farthest beyond it, the ``time`` [s] it first left it,
        its own largest excess and time beyond, and ``joints``: every joint that left it, in
        the order they first did."""
        if self.limits is None:
            return {}
        out = {kind: {"time_beyond": self.steps[kind] * self.dt, "max_excess": self.peak[kind]}
               for kind in self.KINDS}
        for kind, (steps, peak, first) in self.joints.items():
            left = np.flatnonzero(first >= 0)
            order = left[np.lexsort((-peak[left], first[left]))]
            j = int(left[np.argmax(peak[left])])
            out[kind]["worst"] = {"joint": self._name(j), "time": float(first[j] * self.dt),
                                  "max_excess": float(peak[j]),
                                  "time_beyond": float(steps[j] * self.dt)}
            out[kind]["joints"] = [self._name(int(i)) for i in order]
        return out
