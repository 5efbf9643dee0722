"""Vector trajectories: polynomials, splines through via points and sinusoids."""

from math import factorial

import numpy as np

from stack.errors import InvalidArgument
from stack.trajectories.base import (
    Sample,
    Trajectory,
    as_array,
    as_scalar,
    as_times,
    as_vector,
)


def _horner(coefficients: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Evaluate ``sum_k coefficients[k] * tau**k`` (ascending powers, broadcasting)."""
    result = np.zeros(np.broadcast_shapes(coefficients.shape[1:], tau.shape))
    for c in coefficients[::-1]:
        result = result * tau + c
    return result


def _polynomial_sample(coefficients: np.ndarray, tau: np.ndarray) -> Sample:
    """Value and first two derivatives of a polynomial in ascending powers of ``tau``.

    ``coefficients`` has shape ``(degree + 1, ..., dim)``; ``tau`` has shape ``(N, 1)``.
    """
    k = np.arange(len(coefficients)).reshape((-1,) + (1,) * (coefficients.ndim - 1))
    return Sample(
        _horner(coefficients, tau),
        _horner((k * coefficients)[1:], tau),
        _horner((k * (k - 1) * coefficients)[2:], tau),
    )


def _derivative_row(order: int, tau: float, n: int) -> list[float]:
    """Row of d^order/dt^order [1, t, ..., t^(n-1)] at ``t = tau``."""
    return [
        factorial(j) / factorial(j - order) * tau ** (j - order) if j >= order else 0.0
        for j in range(n)
    ]


def _hold(sample: Sample, t: np.ndarray, t0: float, tf: float) -> Sample:
    """Zero the derivatives of ``sample`` (taken at ``t`` clipped to [t0, tf]) outside it."""
    inside = ((t >= t0) & (t <= tf))[:, None]
    return Sample(
        sample.value,
        np.where(inside, sample.derivative, 0.0),
        np.where(inside, sample.second_derivative, 0.0),
    )


def _clamped_spline(times, points, v0, vf) -> np.ndarray:
    """Segment coefficients, shape (K - 1, 4, dim), of the C2 cubic spline with end velocities.

    The knot velocities solve the tridiagonal continuity conditions on the second derivative;
    each segment is then the cubic Hermite polynomial in ``t - times[i]``.
    """
    h = np.diff(times)[:, None]
    slope = np.diff(points, axis=0) / h
    k = len(times)
    matrix = np.zeros((k, k))
    rhs = np.empty(points.shape)
    matrix[0, 0] = matrix[-1, -1] = 1.0
    rhs[0], rhs[-1] = v0, vf
    i = np.arange(1, k - 1)
    matrix[i, i - 1] = h[1:, 0]
    matrix[i, i] = 2.0 * (h[:-1, 0] + h[1:, 0])
    matrix[i, i + 1] = h[:-1, 0]
    rhs[1:-1] = 3.0 * (h[1:] * slope[:-1] + h[:-1] * slope[1:])
    v = np.linalg.solve(matrix, rhs)
    return np.stack(
        [
            points[:-1],
            v[:-1],
            (3.0 * slope - 2.0 * v[:-1] - v[1:]) / h,
            (v[:-1] + v[1:] - 2.0 * slope) / h**2,
        ],
        axis=1,
    )


class _BoundaryPolynomial(Trajectory):
    """Polynomial on [0, tf] fixed by its derivatives of order 0, 1, ... at both ends.

    Parameters
    ----------
    start, end : list of (str, array_like)
        Parameter names and values of the derivatives of order 0, 1, ... at ``t = 0`` and
        ``t = tf``; ``end[0]`` (the final value) sets the dimension.
    tf : float
        Duration [s], > 0.

    Attributes
    ----------
    coefficients : ndarray, shape (degree + 1, dim)
        ``coefficients[k]`` multiplies ``t**k``.
    """

    def __init__(self, start: list, end: list, tf: float):
        owner = type(self).__name__
        final = (end[0][0], as_vector(owner, *end[0]))
        start = [as_vector(owner, name, value, like=final) for name, value in start]
        end = [as_vector(owner, name, value, like=final) for name, value in end]
        self.dim = final[1].size
        self.tf = self.duration = as_scalar(owner, "tf", tf, positive=True)
        n = len(start) + len(end)
        matrix = [
            _derivative_row(order, tau, n) for tau in (0.0, self.tf) for order in range(len(start))
        ]
        self.coefficients = np.linalg.solve(np.array(matrix), np.array(start + end))

    def sample_many(self, t: np.ndarray) -> Sample:
        t = as_times(type(self).__name__, t)
        sample = _polynomial_sample(self.coefficients, np.clip(t, 0.0, self.tf)[:, None])
        return _hold(sample, t, 0.0, self.tf)


class Cubic(_BoundaryPolynomial):
    """Cubic polynomial with given value and velocity at ``t = 0`` and ``t = tf``.

    Parameters
    ----------
    q0, v0 : array_like, shape (dim,)
        Initial value [unit] and velocity [unit/s].
    qf, vf : array_like, shape (dim,)
        Final value [unit] and velocity [unit/s].
    tf : float
        Duration [s], > 0.
    """

    def __init__(self, q0, v0, qf, vf, tf: float):
        super().__init__([("q0", q0), ("v0", v0)], [("qf", qf), ("vf", vf)], tf)


class Quintic(_BoundaryPolynomial):
    """Quintic polynomial with given value, velocity and acceleration at both ends.

    Parameters
    ----------
    q0, v0, a0 : array_like, shape (dim,)
        Initial value [unit], velocity [unit/s] and acceleration [unit/s^2].
    qf, vf, af : array_like, shape (dim,)
        Final value [unit], velocity [unit/s] and acceleration [unit/s^2].
    tf : float
        Duration [s], > 0.
    """

    def __init__(self, q0, v0, a0, qf, vf, af, tf: float):
        super().__init__(
            [("q0", q0), ("v0", v0), ("a0", a0)], [("qf", qf), ("vf", vf), ("af", af)], tf
        )


class MinimumJerk(Quintic):
    """Rest-to-rest quintic ``q0 + (qf - q0) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = t / tf``.

    Parameters
    ----------
    q0, qf : array_like, shape (dim,)
        Initial and final value [unit].
    tf : float
        Duration [s], > 0.
    """

    def __init__(self, q0, qf, tf: float):
        zero = np.zeros_like(as_vector(type(self).__name__, "qf", qf))
        super().__init__(q0, zero, zero, qf, zero, zero, tf)


class ViaPoints(Trajectory):
    """C2 cubic spline through via points with clamped end velocities.

    Before ``times[0]`` it holds ``points[0]``, after ``times[-1]`` it holds ``points[-1]``,
    both with zero derivatives.

    Parameters
    ----------
    times : array_like, shape (K,)
        Strictly increasing knot times [s], ``times[0] >= 0``, ``K >= 2``.
    points : array_like, shape (K, dim)
        Values at the knots [unit].
    v0, vf : array_like, shape (dim,), optional
        Velocities at ``times[0]`` and ``times[-1]`` [unit/s]; zero by default.

    Attributes
    ----------
    coefficients : ndarray, shape (K - 1, 4, dim)
        ``coefficients[i, k]`` multiplies ``(t - times[i])**k`` on segment ``i``.
    """

    def __init__(self, times, points, v0=None, vf=None):
        owner = type(self).__name__
        self.points = as_array(owner, "points", points)
        if self.points.ndim != 2 or self.points.shape[0] < 2 or self.points.shape[1] < 1:
            raise InvalidArgument(
                f"{owner}: points has shape {self.points.shape}, expected (K, dim) with K >= 2"
            )
        self.times = as_array(owner, "times", times)
        if self.times.shape != self.points.shape[:1]:
            raise InvalidArgument(
                f"{owner}: times has shape {self.times.shape}, "
                f"expected {self.points.shape[:1]} like the rows of points"
            )
        if np.any(np.diff(self.times) <= 0):
            raise InvalidArgument(f"{owner}: times must be strictly increasing, got {self.times}")
        if self.times[0] < 0:
            raise InvalidArgument(f"{owner}: times[0] must be >= 0, got {self.times[0]}")
        first = ("points[0]", self.points[0])
        self.v0 = np.zeros_like(first[1]) if v0 is None else as_vector(owner, "v0", v0, first)
        self.vf = np.zeros_like(first[1]) if vf is None else as_vector(owner, "vf", vf, first)
        self.dim = self.points.shape[1]
        self.duration = float(self.times[-1])
        self.coefficients = _clamped_spline(self.times, self.points, self.v0, self.vf)

    def sample_many(self, t: np.ndarray) -> Sample:
        t = as_times(type(self).__name__, t)
        clipped = np.clip(t, self.times[0], self.times[-1])
        segment = np.clip(
            np.searchsorted(self.times, clipped, side="right") - 1, 0, len(self.times) - 2
        )
        tau = (clipped - self.times[segment])[:, None]
        sample = _polynomial_sample(np.swapaxes(self.coefficients[segment], 0, 1), tau)
        return _hold(sample, t, self.times[0], self.times[-1])

    def _describe(self) -> str:
        return f"knots={len(self.times)}, tf={self.duration} s"


class Sine(Trajectory):
    """Elementwise sinusoid ``offset + amplitude * sin(omega t + phase)``; endless.

    Parameters
    ----------
    offset, amplitude : array_like, shape (dim,)
        Mean value and amplitude [unit].
    omega : array_like, shape (dim,)
        Angular frequency [rad/s].
    phase : array_like, shape (dim,)
        Phase at ``t = 0`` [rad].
    """

    def __init__(self, offset, amplitude, omega, phase):
        owner = type(self).__name__
        self.offset = as_vector(owner, "offset", offset)
        like = ("offset", self.offset)
        self.amplitude = as_vector(owner, "amplitude", amplitude, like)
        self.omega = as_vector(owner, "omega", omega, like)
        self.phase = as_vector(owner, "phase", phase, like)
        self.dim = self.offset.size
        self.duration = None

    def sample_many(self, t: np.ndarray) -> Sample:
        angle = self.omega * as_times(type(self).__name__, t)[:, None] + self.phase
        sin, cos = np.sin(angle), np.cos(angle)
        return Sample(
            self.offset + self.amplitude * sin,
            self.amplitude * self.omega * cos,
            -self.amplitude * self.omega**2 * sin,
        )

    def _describe(self) -> str:
        return f"omega={self.omega.tolist()} rad/s"


def report_joint_sine() -> Sine:
    """The report's joint reference ``[pi/2 sin(0.2 t), pi/3 - pi/4 cos(0.5 t)]`` [rad]."""
    return Sine(
        offset=[0.0, np.pi / 3],
        amplitude=[np.pi / 2, -np.pi / 4],
        omega=[0.2, 0.5],
        phase=[0.0, np.pi / 2],
    )
