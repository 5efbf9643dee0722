"""Common interface of all trajectories and the argument checks they share."""

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from stack import _checks as checks
from stack.errors import InvalidArgument


class Sample(NamedTuple):
    """Value of a trajectory and its exact time derivatives.

    Arrays have shape ``(dim,)`` from :meth:`Trajectory.sample` and ``(N, dim)`` from
    :meth:`Trajectory.sample_many`.
    """

    value: np.ndarray
    """Coordinates [unit]."""
    derivative: np.ndarray
    """First time derivative [unit/s]."""
    second_derivative: np.ndarray
    """Second time derivative [unit/s^2]."""


class Trajectory(ABC):
    """A time-parametrised curve in ``dim`` coordinates with analytic derivatives.

    Attributes
    ----------
    dim : int
        Number of coordinates.
    duration : float or None
        End time [s] of a finite trajectory; ``None`` for periodic or endless ones.

    Notes
    -----
    A finite trajectory holds its initial value before it starts and its final value after
    ``duration``, both with zero derivatives.
    """

    dim: int
    duration: float | None

    @abstractmethod
    def sample_many(self, t: np.ndarray) -> Sample:
        """Evaluate the trajectory at many times.

        Parameters
        ----------
        t : array_like, shape (N,)
            Times [s].

        Returns
        -------
        Sample
            Arrays of shape ``(N, dim)``.
        """

    def sample(self, t: float) -> Sample:
        """Evaluate the trajectory at one time ``t`` [s]; arrays have shape ``(dim,)``."""
        t = as_scalar(type(self).__name__, "t", t)
        return Sample(*(rows[0] for rows in self.sample_many(np.array([t]))))

    def _describe(self) -> str:
        """Parameters shown by ``repr`` after ``dim``."""
        return f"tf={self.duration} s"

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dim={self.dim}, {self._describe()})"


def as_array(owner: str, name: str, value) -> np.ndarray:
    """Return ``value`` as a new finite float array, or raise InvalidArgument."""
    return checks.as_array(f"{owner}: {name}", value)


def as_vector(owner: str, name: str, value, like: tuple[str, np.ndarray] | None = None):
    """Return ``value`` as a finite 1-D float array.

    Parameters
    ----------
    owner, name : str
        Class and parameter name used in error messages.
    value : array_like
        The vector.
    like : (str, ndarray), optional
        Name and value of a checked vector whose shape ``value`` must have.
    """
    array = as_array(owner, name, value)
    if like is not None and array.shape != like[1].shape:
        raise InvalidArgument(
            f"{owner}: {name} has shape {array.shape}, expected {like[1].shape} like {like[0]}"
        )
    if array.ndim != 1 or array.size == 0:
        raise InvalidArgument(
            f"{owner}: {name} has shape {array.shape}, expected a non-empty 1-D vector"
        )
    return array


def as_scalar(owner: str, name: str, value, positive: bool = False) -> float:
    """Return ``value`` as a finite float, optionally required to be > 0."""
    array = as_array(owner, name, value)
    if array.ndim != 0:
        raise InvalidArgument(f"{owner}: {name} has shape {array.shape}, expected a scalar")
    if positive and not array > 0:
        raise InvalidArgument(f"{owner}: {name} must be > 0, got {float(array)}")
    return float(array)


def as_times(owner: str, t) -> np.ndarray:
    """Return the sample times ``t`` [s] as a finite 1-D float array."""
    t = as_array(owner, "t", t)
    if t.ndim != 1:
        raise InvalidArgument(f"{owner}: t has shape {t.shape}, expected a 1-D array of times")
    return t
