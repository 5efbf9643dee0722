"""Task-space trajectories: circles and straight lines (plus the generic :class:`ViaPoints`)."""

import numpy as np

from stack.errors import InvalidArgument
from stack.trajectories.base import Sample, Trajectory, as_scalar, as_times, as_vector
from stack.trajectories.joint import MinimumJerk, ViaPoints

__all__ = ["Circle", "FixedOrientation", "Line", "ViaPoints", "report_circle"]


class Circle(Trajectory):
    """Uniform motion on a circle: ``centre + radius (cos(a) u + sin(a) w)``.

    The angle is ``a = omega t + phase``; the trajectory is endless (``duration`` is None).

    Parameters
    ----------
    centre : array_like, shape (2,) or (3,)
        Centre [m].
    radius : float
        Radius [m], > 0.
    omega : float
        Angular velocity [rad/s].
    axis_u, axis_w : array_like, shape like centre, optional
        Orthonormal vectors spanning the plane of the circle; the first two unit vectors
        by default.
    phase : float
        Angle ``a`` at ``t = 0`` [rad].
    """

    def __init__(
        self, centre, radius: float, omega: float, axis_u=None, axis_w=None, phase: float = 0.0
    ):
        owner = type(self).__name__
        self.centre = as_vector(owner, "centre", centre)
        if self.centre.size not in (2, 3):
            raise InvalidArgument(
                f"{owner}: centre has shape {self.centre.shape}, expected (2,) or (3,)"
            )
        self.dim = self.centre.size
        self.duration = None
        self.radius = as_scalar(owner, "radius", radius, positive=True)
        self.omega = as_scalar(owner, "omega", omega)
        self.phase = as_scalar(owner, "phase", phase)
        basis = np.eye(self.dim)
        like = ("centre", self.centre)
        self.u = basis[0] if axis_u is None else as_vector(owner, "axis_u", axis_u, like)
        self.w = basis[1] if axis_w is None else as_vector(owner, "axis_w", axis_w, like)
        for name, axis in (("axis_u", self.u), ("axis_w", self.w)):
            if abs(np.linalg.norm(axis) - 1.0) > 1e-9:
                raise InvalidArgument(
                    f"{owner}: {name} must have unit length, got norm {np.linalg.norm(axis)}"
                )
        if abs(self.u @ self.w) > 1e-9:
            raise InvalidArgument(
                f"{owner}: axis_u and axis_w must be orthogonal, got dot product {self.u @ self.w}"
            )

    def sample_many(self, t: np.ndarray) -> Sample:
        angle = (self.omega * as_times(type(self).__name__, t) + self.phase)[:, None]
        cos = self.radius * np.cos(angle)
        sin = self.radius * np.sin(angle)
        return Sample(
            self.centre + cos * self.u + sin * self.w,
            self.omega * (cos * self.w - sin * self.u),
            -(self.omega**2) * (cos * self.u + sin * self.w),
        )

    def _describe(self) -> str:
        return f"radius={self.radius} m, omega={self.omega} rad/s"


def report_circle() -> Circle:
    """The report's task reference ``[0.4 + 0.3 sin(0.2 t), 0.4 - 0.3 cos(0.2 t)]`` [m]."""
    return Circle(centre=[0.4, 0.4], radius=0.3, omega=0.2, phase=-np.pi / 2)


class Line(Trajectory):
    """Straight segment from ``start`` to ``end`` with minimum-jerk time scaling.

    Velocity and acceleration are zero at both ends; outside [0, duration] the end points
    are held.

    Parameters
    ----------
    start, end : array_like, shape (dim,)
        End points [m].
    duration : float
        Duration [s], > 0.
    """

    def __init__(self, start, end, duration: float):
        owner = type(self).__name__
        self.end = as_vector(owner, "end", end)
        self.start = as_vector(owner, "start", start, like=("end", self.end))
        self.dim = self.end.size
        self.duration = as_scalar(owner, "duration", duration, positive=True)
        self._scaling = MinimumJerk([0.0], [1.0], self.duration)

    def sample_many(self, t: np.ndarray) -> Sample:
        s = self._scaling.sample_many(as_times(type(self).__name__, t))
        step = self.end - self.start
        return Sample(self.start + s.value * step, s.derivative * step, s.second_derivative * step)


class FixedOrientation(Trajectory):
    """A pose reference: a 3-D position trajectory with a constant orientation.

    The value is [p, r] with r = log₃(R) the rotation vector [m, rad]; the derivatives are
    [ṗ, ω] and [p̈, ω̇] with ω = ω̇ = 0 (the convention of the ``pose`` task space).

    Parameters
    ----------
    position : Trajectory of dim 3
        The position part [m].
    rotation : array_like, shape (3, 3)
        The world orientation to hold (a rotation matrix).
    """

    def __init__(self, position: Trajectory, rotation):
        owner = type(self).__name__
        if position.dim != 3:
            raise InvalidArgument(f"{owner}: position has dim {position.dim}, expected 3")
        R = np.asarray(rotation, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or not np.isclose(
            np.linalg.det(R), 1.0, atol=1e-9
        ):
            raise InvalidArgument(f"{owner}: rotation must be a 3×3 rotation matrix")
        import pinocchio as pin

        self.position, self.rotation = position, R
        self.rotation_vector = np.asarray(pin.log3(R), dtype=float)
        self.dim, self.duration = 6, position.duration

    def sample_many(self, t: np.ndarray) -> Sample:
        s = self.position.sample_many(t)
        n = len(s.value)
        zero = np.zeros((n, 3))
        r = np.broadcast_to(self.rotation_vector, (n, 3))
        return Sample(np.hstack((s.value, r)), np.hstack((s.derivative, zero)),
                      np.hstack((s.second_derivative, zero)))

    def _describe(self) -> str:
        return f"position={self.position!r}"
