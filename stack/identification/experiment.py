"""The identification experiment on the simulated plant, and what its sensors record.

The excitation is tracked by computed torque on the *nominal* model (the one being identified)
with joint gains Kp, Kd, evaluated continuously: the law runs inside every stage of the RK4
step, as an analogue servo would, so the recorded motion is smooth and the derivatives taken
from it converge at the differentiator's order (a torque held over each control period would
make the acceleration jump at every sample). The plant is :class:`stack.sim.Plant` with the
run's friction and mismatch (the truth the identification should find).

Sensors, sampled every ``dt``: joint positions q [rad] with Gaussian noise σ_q, and the joint
torques τ [N·m] (the motor's, friction included in what the joint feels) with noise σ_τ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from stack.errors import InvalidArgument

__all__ = ["Recording", "measured", "record"]


@dataclass
class Recording:
    """What the sensors gave, and the truth behind it (for tests and the report)."""

    t: np.ndarray  # (N,) [s]
    q: np.ndarray  # (N, nv) measured [rad]
    tau: np.ndarray  # (N, nv) measured [N·m]
    q_true: np.ndarray
    v_true: np.ndarray
    a_true: np.ndarray
    tau_true: np.ndarray
    dt: float
    noise: tuple


def record(plant, trajectory, duration: float, dt: float = 1e-3, *, kp: float = 400.0,
           kd: float = 40.0, noise=(0.0, 0.0), seed: int = 0) -> Recording:
    """Run ``trajectory`` on ``plant`` for ``duration`` [s] and sample it every ``dt`` [s]."""
    robot = plant.robot
    if robot.nq != robot.nv:
        raise InvalidArgument("identification takes arms whose joints are all revolute or "
                              "prismatic with limits (nq = nv)")
    nominal, data = robot.model, robot.model.createData()
    n = int(round(duration / dt)) + 1
    t = np.arange(n) * dt

    def torque(tk, q, v):
        s = trajectory.sample_many([tk])
        a_ref = s.second_derivative[0] + kd * (s.derivative[0] - v) + kp * (s.value[0] - q)
        return pin.rnea(nominal, data, q, v, a_ref)

    def f(tk, q, v):
        tau = torque(tk, q, v)
        return plant.acceleration(q, v, tau), tau

    s0 = trajectory.sample_many([0.0])
    q, v = s0.value[0].copy(), s0.derivative[0].copy()
    Q, V, A, TAU = (np.empty((n, robot.nv)) for _ in range(4))
    h = 0.5 * dt
    for k in range(n):
        tk = t[k]
        a1, tau = f(tk, q, v)
        Q[k], V[k], A[k], TAU[k] = q, v, a1, tau
        if k == n - 1:
            break
        v2 = v + h * a1
        a2, _ = f(tk + h, q + h * v, v2)
        v3 = v + h * a2
        a3, _ = f(tk + h, q + h * v2, v3)
        v4 = v + dt * a3
        a4, _ = f(tk + dt, q + dt * v3, v4)
        q = q + (dt / 6.0) * (v + 2 * v2 + 2 * v3 + v4)
        v = v + (dt / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4)
        if not np.all(np.isfinite(v)) or np.abs(v).max() > 1e3:
            raise InvalidArgument(f"the excitation diverged at t = {tk:.4g} s")
    return measured(Recording(t, Q, TAU, Q, V, A, TAU, dt, (0.0, 0.0)), noise, seed)


def measured(recording: Recording, noise, seed: int = 0) -> Recording:
    """The same motion as the sensors read it with Gaussian noise (σ_q [rad], σ_τ [N·m]) of
    seed ``seed``."""
    sigma_q, sigma_tau = (float(x) for x in noise)
    if sigma_q < 0 or sigma_tau < 0:
        raise InvalidArgument(f"noise must be non-negative [rad, N·m], got {noise}")
    r, rng = recording, np.random.default_rng(seed)
    q = r.q_true + rng.normal(0.0, sigma_q, r.q_true.shape) if sigma_q else r.q_true.copy()
    tau = r.tau_true + rng.normal(0.0, sigma_tau, r.tau_true.shape) if sigma_tau \
        else r.tau_true.copy()
    return Recording(r.t, q, tau, r.q_true, r.v_true, r.a_true, r.tau_true, r.dt,
                     (sigma_q, sigma_tau))
