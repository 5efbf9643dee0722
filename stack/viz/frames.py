"""A run as the views need it: checked samples and the frames of an animation.

A run is its times ``t`` (K,) [s], non-decreasing, and configurations ``q`` (K, nq) [rad] of a
:class:`stack.Robot`; world points are (K, 3) [m]. :func:`animation_frames` resamples a run at a
fixed frame rate on the configuration manifold (``pin.interpolate``), ending exactly on
``q[-1]``: the frames :meth:`stack.viz.arm_view.ArmView.record_animation` sends to a browser,
in one :class:`SetAnimation` command. Nothing here imports meshcat.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.errors import InvalidArgument

__all__ = ["SetAnimation", "animation_frames"]

_LOOP_ONCE = 2200  # THREE.LoopOnce
_LOOP_REPEAT = 2201  # THREE.LoopRepeat


class SetAnimation:
    """meshcat's SetAnimation with three.js's loop mode and clamping exposed."""

    def __init__(self, animation, play: bool, repetitions: int):
        self.animation, self.play, self.repetitions = animation, play, repetitions

    def lower(self) -> dict:
        once = self.repetitions == 1
        return {
            "type": "set_animation",
            "animations": self.animation.lower(),
            "options": {
                "play": bool(self.play),
                "repetitions": int(self.repetitions),
                "loopMode": _LOOP_ONCE if once else _LOOP_REPEAT,
                "clampWhenFinished": True,
            },
            "path": "",
        }


def _check_run(robot, t, q) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise InvalidArgument(f"t must be a 1-D array of times [s], got shape {t.shape}")
    if q.ndim != 2 or q.shape != (t.size, robot.nq):
        raise InvalidArgument(
            f"q must have shape (len(t), nq) = ({t.size}, {robot.nq}), got {q.shape}"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise InvalidArgument("t and q must be finite")
    if np.any(np.diff(t) < 0):
        raise InvalidArgument("t must be non-decreasing")
    return t, q


def _check_points(name: str, points) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1:
        raise InvalidArgument(f"{name} must have shape (K, 3) of world points [m], got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InvalidArgument(f"{name} must be finite")
    return pts


def animation_frames(robot, t, q, fps: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """The configurations an animation shows: ``q`` resampled at ``fps`` frames per second.

    Frame ``k`` is at run time ``t[0] + min(k / fps, t[-1] - t[0])``, interpolated on the
    configuration manifold (``pin.interpolate``); the last frame, number
    ``ceil((t[-1] - t[0]) * fps)``, is exactly ``q[-1]``.

    Returns
    -------
    times : (N,) run times of the frames [s]; ``qs`` : (N, nq) configurations.
    """
    t, q = _check_run(robot, t, q)
    if not fps > 0:
        raise InvalidArgument(f"fps must be positive, got {fps!r}")
    duration = float(t[-1] - t[0])
    last = max(1, int(np.ceil(duration * fps - 1e-9)))
    times = t[0] + np.minimum(np.arange(last + 1) / fps, duration)
    qs = np.empty((last + 1, robot.nq))
    for k, tk in enumerate(times):
        i = int(np.searchsorted(t, tk, side="right")) - 1
        i = min(max(i, 0), t.size - 1)
        if i >= t.size - 1 or t[i + 1] == t[i]:
            qs[k] = q[i]
        else:
            alpha = (tk - t[i]) / (t[i + 1] - t[i])
            qs[k] = pin.interpolate(robot.model, q[i], q[i + 1], alpha)
    qs[-1] = q[-1]
    return times, qs
