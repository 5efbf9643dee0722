"""Training data for a learned residual: (q, v, a) and r = τ − τ_model(q, v, a) from run logs.

Each log's q and applied τ are filtered and q differentiated exactly as the identification
does (:func:`stack.identification.estimate.derivatives`: a zero-phase Butterworth low-pass of
cut-off ``cutoff`` [Hz], the five-point differences, the first and last 0.25 s dropped,
decimation to 1 / (2.5 cut-off) s), keeping the samples at velocity reversals and slow
joints that identification drops for its Coulomb column (a residual has none: the learned
function is what it is there too). τ_model = RNEA of the controller's model (the arm the log
ran, its URDF inertias): r is the torque the rigid-body model does not explain [N·m].

Held-out data: the log's time is cut in blocks of :data:`BLOCK` s and every
:data:`HOLD_EVERY`-th block (the 4th, 8th, …) is held out (25 %): it checks the fit where the
motion interpolates the training data, as a law tracking the same reference needs, without
the neighbouring samples of a held-out one (filtered: correlated) in the training set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from stack.errors import InvalidArgument
from stack.identification.estimate import derivatives

__all__ = ["BLOCK", "HOLD_EVERY", "Samples", "input_names", "samples_of"]

BLOCK = 2.0  # [s]: the held-out split's block length
HOLD_EVERY = 4  # every 4th block is held out
DEFAULT_CUTOFF = 20.0  # [Hz]: a log's torques are held over each period (identification's)


@dataclass
class Samples:
    """Stacked samples of one or more logs."""

    X: np.ndarray  # (N, 3 nv) inputs (q [rad], v [rad/s], a [rad/s²])
    r: np.ndarray  # (N, nv) residual torques [N·m]
    t: np.ndarray  # (N,) time in its log [s]
    held_out: np.ndarray  # (N,) bool
    log: np.ndarray  # (N,) index of its log

    def __add__(self, other: Samples) -> Samples:
        return Samples(*(np.concatenate([getattr(self, k), getattr(other, k)])
                         for k in ("X", "r", "t", "held_out", "log")))


def input_names(nv: int) -> list[str]:
    return [f"{s}{j + 1}" for s in ("q", "v", "a") for j in range(nv)]


def samples_of(model: pin.Model, log: dict, index: int = 0,
               cutoff: float | None = DEFAULT_CUTOFF) -> Samples:
    """The samples of one log (``t``, ``q``, ``tau``, ``dt`` as
    :func:`stack.cli.identify._read_log` returns them) against ``model``."""
    t = np.asarray(log["t"], dtype=float)
    q, tau = (np.asarray(log[k], dtype=float) for k in ("q", "tau"))
    dt = float(log["dt"])
    keep, q, v, a, tau = derivatives(t, q, tau, dt, cutoff, reversals=True)
    if not keep.any():
        raise InvalidArgument(f"log {index + 1}: no sample left after the filter's and the "
                              f"differences' edges ({t[-1] - t[0]:.3g} s): record longer")
    q, v, a, tau, t = q[keep], v[keep], a[keep], tau[keep], t[keep]
    data = model.createData()
    tau_model = np.array([pin.rnea(model, data, q[k], v[k], a[k]) for k in range(len(t))])
    block = np.floor((t - t[0]) / BLOCK).astype(int)
    held = (block % HOLD_EVERY) == HOLD_EVERY - 1
    return Samples(np.hstack([q, v, a]), tau - tau_model, t, held,
                   np.full(len(t), index))
