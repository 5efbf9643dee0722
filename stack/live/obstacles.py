"""A live run's obstacles: moved from the page, and the distances of every step recorded.

:class:`LiveObstacles` wraps the run's :class:`~stack.collision.distance.Collision` (the
plant's). A move goes through :meth:`~stack.collision.distance.Collision.move_obstacle`, which
changes the one place that holds the obstacle's placement, the geometry model: a QP law's copy
of the pairs shares it, so the law's collision rows and the plant's report both use the new
position from the next step. A position that would overlap the arm's base is refused (the
obstacle stays). At every step the session records the closest pair at the step's q (as
``track.py``'s runner does: ``d_min`` [m], ``d_min_pair``, ``d_witness`` (6,) [m]) and where
the obstacles were (``obstacle_position``, (3 n,) [m]: x, y, z of each in order).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.collision.report import collision_metrics
from stack.errors import InvalidArgument

__all__ = ["LiveObstacles", "TRAVEL"]

TRAVEL = 0.3  # a slider moves an obstacle's coordinate this fraction of the arm's size each way


def arm_size(robot) -> float:
    """The largest distance between two joint origins or the end-effector frame at home [m]
    (at least 0.1 m)."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.home)
    points = [data.oMi[j].translation for j in range(robot.model.njoints)]
    points.append(pin.updateFramePlacement(robot.model, data, robot.ee_frame_id).translation)
    p = np.array(points)
    return max(0.1, float(np.max(np.linalg.norm(p[:, None] - p[None], axis=2))))


class LiveObstacles:
    """The obstacles of a live run and its per-step distance record (the module docstring).

    Parameters
    ----------
    collision : the run's :class:`~stack.collision.distance.Collision` (the plant's).
    robot : the arm (its size sets the sliders' travel).
    """

    def __init__(self, collision, robot):
        self.collision = collision
        self.names = [o.name for o in collision.obstacles]
        self.start = collision.obstacle_positions().copy()
        self.travel = TRAVEL * arm_size(robot)
        self.version = 0  # counts the moves (a view redraws the obstacles when it changes)
        self._rows: list[tuple] = []

    @property
    def positions(self) -> np.ndarray:
        """Every obstacle's centre now, (n, 3) [m, world]."""
        return self.collision.obstacle_positions()

    def slider_range(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) [m] of obstacle ``index``'s x, y, z: its start ± the travel."""
        return self.start[index] - self.travel, self.start[index] + self.travel

    def move(self, index: int, position) -> str:
        """Move obstacle ``index`` to ``position`` [m]; returns "" when done, else why not
        (the obstacle then stays)."""
        try:
            self.collision.move_obstacle(index, position)
        except InvalidArgument as exc:
            return str(exc)
        self.version += 1
        return ""

    def reset(self) -> None:
        """Every obstacle back where the run started it."""
        for i, p in enumerate(self.start):
            if not np.array_equal(self.positions[i], p):
                self.move(i, p)

    def closest(self, q) -> tuple[float, int, np.ndarray, np.ndarray]:
        """(d_min [m], its pair's index, witness point on a, on b [m]) at q."""
        return self.collision.closest(q)

    def record(self, q) -> None:
        """Record the closest pair at the step's q and where the obstacles are."""
        d, k, pa, pb = self.collision.closest(q)
        self._rows.append((d, k, np.concatenate([pa, pb]), self.positions.reshape(-1)))

    def clear(self) -> None:
        self._rows = []

    def columns(self, steps: int) -> dict[str, np.ndarray]:
        """The log's columns for the first ``steps`` recorded steps."""
        rows = self._rows[:steps]
        n = 3 * len(self.names)
        out = {"d_min": np.array([r[0] for r in rows], dtype=float),
               "d_min_pair": np.array([r[1] for r in rows], dtype=int),
               "d_witness": np.array([r[2] for r in rows], dtype=float).reshape(-1, 6)}
        if n:
            out["obstacle_position"] = np.array([r[3] for r in rows],
                                                dtype=float).reshape(-1, n)
        return out

    def metrics(self, t: np.ndarray, columns: dict, dt: float) -> dict:
        """``metrics.collision`` of the session (:func:`collision_metrics`)."""
        c = self.collision
        return collision_metrics(t, columns["d_min"], columns["d_min_pair"], c.names, c.margin,
                                 dt)
