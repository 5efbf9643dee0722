"""Batched rollouts: B closed loops of the same arm in lockstep, at C++ speed.

States are NumPy arrays of shape (n, B), one column per rollout; the rigid-body work of a step
is one call of Pinocchio's ``rneaInParallel`` / ``abaInParallel`` over a ``ModelPool`` (OpenMP,
``threads`` threads), so Python's overhead is paid once per step, not once per rollout.

What may differ between rollouts: gains (per rollout, per axis), initial states, friction b and
c, and torque limits. The plant's model (including a mismatch) is the same for every rollout:
a ``ModelPool`` holds one model per *thread*, not per rollout.

The laws with a batched form are the registry's rows with ``batched`` (a ``compute_batch``
beside the law's Python body: the joint-space torque laws whose Pinocchio work is RNEA). Their
arithmetic is the single-rollout body's, in the same order, so results agree with
:func:`stack.sim.simulate` to rounding (tested to 1e-12).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from stack.controllers.registry import LAWS, law
from stack.errors import InvalidArgument
from stack.model.robot import Robot
from stack.reference import ReferenceArrays
from stack.sim.integrators import INTEGRATORS
from stack.sim.runner import STATE_BOUND

BATCHED = tuple(name for name, spec in LAWS.items() if spec.batched)


def _per_rollout(name: str, value, nv: int, batch: int) -> np.ndarray:
    """A gain or parameter as an (nv, B) array: scalar, (B,), (nv,) or (nv, B)."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        return np.full((nv, batch), float(array))
    if array.shape == (batch,):
        return np.broadcast_to(array, (nv, batch)).copy()
    if array.shape == (nv,):
        return np.broadcast_to(array[:, None], (nv, batch)).copy()
    if array.shape == (nv, batch):
        return array.copy()
    raise InvalidArgument(
        f"{name} has shape {array.shape}; expected a scalar, ({batch},) per rollout, ({nv},) per "
        f"axis or ({nv}, {batch})"
    )


class Pool:
    """A ModelPool with its thread count: what the batched calls run on."""

    def __init__(self, model: pin.Model, threads: int):
        if threads < 1:
            raise InvalidArgument(f"threads must be at least 1, got {threads}")
        self.threads = int(threads)
        self.pool = pin.ModelPool(model, self.threads)

    def rnea(self, q, v, a):
        return pin.rneaInParallel(self.threads, self.pool, q, v, a).reshape(q.shape)

    def aba(self, q, v, tau):
        return pin.abaInParallel(self.threads, self.pool, q, v, tau).reshape(q.shape)


class BatchController:
    """A batched law: ``body`` is its ``compute_batch``; each gain is an (nv, B) array, one
    column per rollout, set as an attribute by the law's own name (``kp``, ``kd``, ``ki``)."""

    def __init__(self, name: str, pool: Pool, body: Callable, gains: dict[str, np.ndarray]):
        self.name, self.pool, self.body = name, pool, body
        for gain, value in gains.items():
            setattr(self, gain, value)
        self.dt = 0.0

    def reset(self, dt: float, shape) -> None:
        self.dt = dt
        self.integral = np.zeros(shape)

    def rnea(self, q, v, a) -> np.ndarray:
        return self.pool.rnea(q, v, a)

    def gravity(self, q) -> np.ndarray:
        zero = np.zeros_like(q)
        return self.pool.rnea(q, zero, zero)

    def compute(self, q, v, q_d, v_d, a_d) -> np.ndarray:
        """Torques (nv, B) for states (nv, B) and one reference row (nv, 1) broadcast."""
        return self.body(self, q, v, q_d, v_d, a_d)


def make_batch_controller(name, robot: Robot, batch: int, *, kp=4.0, kd=4.0, ki=4.0, threads=1):
    """A batched law ``name`` (one of ``BATCHED``) with per-rollout gains (flags kp, kd, ki)."""
    spec = law(name)
    if not spec.batched:
        raise InvalidArgument(
            f"controller {name!r} has no batched form; batched controllers: {', '.join(BATCHED)}"
        )
    nv = robot.nv
    flags = {"kp": kp, "kd": kd, "ki": ki}
    other = [flag for flag in spec.gain_flags if flag not in flags]
    if other:
        raise InvalidArgument(f"controller {name!r}: batched gains are kp, kd, ki; it takes "
                              f"{', '.join(other)}")
    gains = {}
    for flag, gain in zip(spec.gain_flags, spec.gains):
        value = _per_rollout(gain, flags[flag], nv, batch)
        if np.any(value <= 0) or not np.all(np.isfinite(value)):
            raise InvalidArgument(f"gain {gain} must be positive and finite")
        gains[gain] = value
    return BatchController(name, Pool(robot.model, threads), spec.cls.compute_batch, gains)


class BatchPlant:
    """B copies of one plant model: ABA in parallel, per-rollout friction and torque limits."""

    def __init__(self, model: pin.Model, batch: int, *, friction_b=0.0, friction_c=0.0,
                 torque_limit=None, threads: int = 1):
        nv = model.nv
        if model.nq != nv:
            raise InvalidArgument(
                "batched rollouts need a configuration that is a vector (nq = nv)"
            )
        self.model, self.batch = model, batch
        self.pool = Pool(model, threads)
        self.b = _per_rollout("friction_b", friction_b, nv, batch)
        self.c = _per_rollout("friction_c", friction_c, nv, batch)
        self._friction_on = bool(np.any(self.b) or np.any(self.c))
        self.limit = None if torque_limit is None else _per_rollout(
            "torque_limit", torque_limit, nv, batch)

    def saturate(self, tau):
        return tau if self.limit is None else np.clip(tau, -self.limit, self.limit)

    def acceleration(self, q, v, tau):
        if self._friction_on:
            tau = tau - (self.b * v + self.c * np.sign(v))
        return self.pool.aba(q, v, tau)


def _step(plant: BatchPlant, integrator: str, q, v, tau, dt):
    f = plant.acceleration
    if integrator == "report":
        a = f(q, v, tau)
        return q + (v * dt + (0.5 * dt * dt) * a), v + a * dt
    if integrator == "semi-implicit":
        v_next = v + f(q, v, tau) * dt
        return q + v_next * dt, v_next
    h = 0.5 * dt
    a1 = f(q, v, tau)
    v2 = v + h * a1
    a2 = f(q + h * v, v2, tau)
    v3 = v + h * a2
    a3 = f(q + h * v2, v3, tau)
    v4 = v + dt * a3
    a4 = f(q + dt * v3, v4, tau)
    dq = (dt / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
    return q + dq, v + (dt / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)


@dataclass
class BatchLog:
    """Arrays of shape (N, n, B); ``diverged_at`` [s] is NaN for rollouts that did not."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    tau_cmd: np.ndarray
    q_ref: np.ndarray
    diverged_at: np.ndarray

    def joint_rms(self) -> np.ndarray:
        """RMS of |q_ref − q| per rollout [rad], over the rows a rollout ran (as RunLog's)."""
        e = np.linalg.norm(self.q_ref[:, :, None] - self.q, axis=1)
        return np.sqrt(np.nanmean(e**2, axis=0))


def simulate_batch(
    controller: BatchController, plant: BatchPlant, reference: ReferenceArrays, t: np.ndarray,
    q0, v0=None, *, integrator: str = "rk4", state_bound: float = STATE_BOUND,
) -> BatchLog:
    """B closed loops in lockstep, the batched twin of :func:`stack.sim.simulate`."""
    if integrator not in INTEGRATORS:
        raise InvalidArgument(
            f"unknown integrator {integrator!r}; valid integrators: {', '.join(INTEGRATORS)}")
    nv, B = plant.model.nv, plant.batch
    q = _per_rollout("q0", q0, nv, B) if np.ndim(q0) != 2 else np.array(q0, dtype=float)
    v = np.zeros((nv, B)) if v0 is None else (
        _per_rollout("v0", v0, nv, B) if np.ndim(v0) != 2 else np.array(v0, dtype=float))
    if q.shape != (nv, B) or v.shape != (nv, B):
        raise InvalidArgument(f"q0 and v0 must have shape ({nv}, {B})")
    n = len(t)
    dt = float(t[1] - t[0])
    Q = np.full((n, nv, B), np.nan)
    V, TAU, TAU_CMD = np.full_like(Q, np.nan), np.full_like(Q, np.nan), np.full_like(Q, np.nan)
    diverged_at = np.full(B, np.nan)
    alive = np.ones(B, dtype=bool)
    all_alive = True
    bound2 = state_bound * state_bound
    controller.reset(dt, (nv, B))
    q_ref, v_ref, a_ref = reference.q, reference.v, reference.a
    for k in range(n):
        u = controller.compute(q, v, q_ref[k][:, None], v_ref[k][:, None], a_ref[k][:, None])
        tau = plant.saturate(u)
        Q[k], V[k], TAU_CMD[k], TAU[k] = q, v, u, tau
        if k + 1 == n:
            break
        q_next, v_next = _step(plant, integrator, q, v, tau, dt)
        # the single path's rule: |v| per rollout beyond the bound (NaN fails the comparison)
        ok = np.einsum("ij,ij->j", v_next, v_next) < bound2
        if all_alive and ok.all():
            q, v = q_next, v_next
            continue
        bad = alive & ~ok
        diverged_at[bad] = t[k + 1]
        alive &= ok
        all_alive = False
        # rollouts that diverged keep their last finite state (and are marked)
        q = np.where(alive, q_next, q)
        v = np.where(alive, v_next, v)
    for i in np.nonzero(~alive)[0]:  # like the single path's log, a rollout ends where it diverged
        first = int(np.searchsorted(t, diverged_at[i] - 0.5 * dt))
        for array in (Q, V, TAU, TAU_CMD):
            array[first:, :, i] = np.nan
    return BatchLog(t, Q, V, TAU, TAU_CMD, q_ref, diverged_at)
