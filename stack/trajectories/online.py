"""Jerk-limited, time-optimal joint motion with ruckig, and online retargeting.

:class:`RuckigTrajectory` goes through a list of joint targets, each reached at rest (one
ruckig state-to-state segment per target, time-optimal under per-joint velocity, acceleration
and jerk limits). :meth:`RuckigTrajectory.retarget` replans at any time t from the
trajectory's own state there (q, v and a) to a new target: the segments after t are replaced,
so q, v and a stay continuous across the replan (the jerk may jump, as ruckig's does at its
own phase changes). Every segment's derivatives are ruckig's exact ones.
"""

from __future__ import annotations

import numpy as np

from stack.errors import InvalidArgument
from stack.trajectories.base import Sample, Trajectory

JERK = 100.0  # default jerk limit [rad/s³]


class RuckigTrajectory(Trajectory):
    """Rest-to-rest ruckig segments from ``start`` through each of ``targets`` [rad], under
    ``v_max`` [rad/s], ``a_max`` [rad/s²] and ``j_max`` [rad/s³] (scalars or per joint)."""

    def __init__(self, start, targets, v_max, a_max, j_max=JERK):
        from ruckig import InputParameter, Ruckig

        start = np.asarray(start, dtype=float)
        self.dim = len(start)
        limits = []
        for name, value in (("velocity", v_max), ("acceleration", a_max), ("jerk", j_max)):
            value = np.broadcast_to(np.asarray(value, dtype=float), (self.dim,)).copy()
            if not np.all((value > 0) & np.isfinite(value)):
                raise InvalidArgument(f"ruckig needs finite positive {name} limits, got {value}")
            limits.append(value)
        self.v_max, self.a_max, self.j_max = limits
        self._otg = Ruckig(self.dim)
        self._input = InputParameter(self.dim)
        self._input.max_velocity = self.v_max.tolist()
        self._input.max_acceleration = self.a_max.tolist()
        self._input.max_jerk = self.j_max.tolist()
        self.segments: list[tuple[float, object]] = []  # (start time [s], ruckig Trajectory)
        self._rest = [0.0] * self.dim
        zero = np.zeros(self.dim)
        state = (start, zero, zero)
        t = 0.0
        for target in np.atleast_2d(np.asarray(targets, dtype=float)):
            t = self._append(t, state, target)
            state = (target, zero, zero)
        self.duration = t
        self.info = {"timing": "ruckig", "duration": self.duration,
                     "segments": len(self.segments)}

    def _plan(self, state, target):
        from ruckig import Result
        from ruckig import Trajectory as Segment

        q, v, a = (x.tolist() if isinstance(x, np.ndarray) else x for x in state)
        inp = self._input
        inp.current_position, inp.current_velocity, inp.current_acceleration = q, v, a
        inp.target_position = np.asarray(target, dtype=float).tolist()
        inp.target_velocity = inp.target_acceleration = self._rest
        segment = Segment(self.dim)
        result = self._otg.calculate(inp, segment)
        if result not in (Result.Working, Result.Finished):
            raise InvalidArgument(f"ruckig could not plan to {np.round(target, 6).tolist()}: "
                                  f"{result.name}")
        return segment

    def _append(self, t: float, state, target) -> float:
        segment = self._plan(state, target)
        self.segments.append((t, segment))
        return t + segment.duration

    def retarget(self, t: float, target) -> float:
        """Replan from the trajectory's state at ``t`` [s] to ``target`` [rad], at rest; the
        motion before t is kept, the rest replaced. Returns the new duration [s]."""
        target = np.asarray(target, dtype=float)
        if target.shape != (self.dim,) or not np.all(np.isfinite(target)):
            raise InvalidArgument(f"a retarget takes {self.dim} finite joint values [rad]")
        state = self.state(t)
        self.segments = [(t0, seg) for t0, seg in self.segments if t0 < t]
        self.duration = self._append(float(t), state, target)
        self.info.update(duration=self.duration, segments=len(self.segments))
        return self.duration

    def _segment_at(self, t: float):
        index = 0
        for i, (t0, _) in enumerate(self.segments):
            if t >= t0:
                index = i
        return self.segments[index]

    def state(self, t: float):
        """(q, v, a) at time ``t`` [s] as lists: the segment running then, or at rest on the
        last target after it."""
        t0, segment = self._segment_at(t)
        q, v, a = segment.at_time(min(max(t - t0, 0.0), segment.duration))
        if t - t0 >= segment.duration:  # after the segment's end: at rest on its target
            v = a = [0.0] * self.dim
        return q, v, a

    def sample_many(self, t) -> Sample:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        q, v, a = (np.empty((len(t), self.dim)) for _ in range(3))
        for i, ti in enumerate(t):
            q[i], v[i], a[i] = self.state(ti)
        return Sample(q, v, a)

    def _describe(self) -> str:
        return f"{len(self.segments)} segments, ruckig, tf={self.duration:.4g} s"
