"""Argument checks shared by every user-facing entry point (one rule, one place)."""

from __future__ import annotations

import numpy as np

from stack.errors import InvalidArgument


def _numbers(name: str, value) -> np.ndarray:
    """``value`` as a new float array if it holds real numbers (not text, not booleans)."""
    try:
        array = np.asarray(value)
    except ValueError:  # ragged nesting
        array = None
    if array is None or array.dtype.kind not in "iuf":
        raise InvalidArgument(f"{name} must be real numbers, got {value!r}")
    return np.array(array, dtype=float)


def as_array(name: str, value) -> np.ndarray:
    """``value`` as a new finite float array of any shape, or raise InvalidArgument."""
    array = _numbers(name, value)
    if not np.all(np.isfinite(array)):
        raise InvalidArgument(f"{name} must be finite, got {array}")
    return array


def as_vector(name: str, value, size: int | None = None) -> np.ndarray:
    """Return ``value`` as a finite 1-D float array of length ``size`` or raise InvalidArgument."""
    array = _numbers(name, value)
    if array.ndim == 0 and size is not None:
        raise InvalidArgument(f"{name} must have {size} values, got a scalar")
    if array.ndim != 1 or (size is not None and array.shape[0] != size):
        expected = f"({size},)" if size is not None else "a 1-D vector"
        raise InvalidArgument(f"{name} has shape {array.shape}, expected {expected}")
    if not np.all(np.isfinite(array)):
        raise InvalidArgument(f"{name} must be finite, got {array}")
    return array


def as_gain(
    name: str, value, size: int, *, allow_zero: bool = False, any_sign: bool = False
) -> np.ndarray:
    """A gain given as a scalar, a per-axis vector or a (size, size) matrix, as a matrix.

    Scalars and vectors must be positive (non-negative with ``allow_zero``); a matrix must be
    symmetric positive (semi-)definite. ``any_sign`` skips the sign, symmetry and definiteness
    checks (any finite linear map of the right shape, to probe unstable gains).
    """
    array = _numbers(f"gain {name}", value)
    if not np.all(np.isfinite(array)):
        raise InvalidArgument(f"gain {name} must be finite, got {value!r}")
    if array.ndim == 0 or (array.ndim == 1 and array.shape[0] == 1):
        array = np.full(size, float(array.reshape(-1)[0]))
    if array.ndim == 1:
        if array.shape[0] != size:
            raise InvalidArgument(
                f"gain {name} has {array.shape[0]} values, expected 1 or {size} (one per axis)"
            )
        bad = array < 0 if allow_zero else array <= 0
        if np.any(bad) and not any_sign:
            sign = "non-negative" if allow_zero else "positive"
            raise InvalidArgument(f"gain {name} must be {sign}, got {array.tolist()}")
        return np.diag(array)
    if array.shape != (size, size):
        raise InvalidArgument(
            f"gain {name} has shape {array.shape}, expected a scalar, ({size},) or ({size}, {size})"
        )
    if any_sign:
        return array
    if not np.allclose(array, array.T, atol=1e-12):
        raise InvalidArgument(f"gain matrix {name} must be symmetric")
    eig_min = np.linalg.eigvalsh(array).min()
    if eig_min < 0 or (not allow_zero and eig_min <= 0):
        raise InvalidArgument(
            f"gain matrix {name} must be positive definite (min eigenvalue {eig_min:g})"
        )
    return array
