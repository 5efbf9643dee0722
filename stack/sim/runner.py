"""The closed loop: controller + plant + integrator + log, one control step at a time.

At step k (t_k = k·dt, k = 0..N, N = round(duration/dt), as the report's ``t = 0:dt:ts``) the
controller sees the state at t_k and the reference at t_k; its command is saturated, logged
and held over [t_k, t_k+1) while the integrator advances the plant. A kinematic controller's
velocity command drives the joints directly (the log's ``v`` holds it). The run stops at the
first NaN/inf or state beyond ``state_bound``, keeping every row up to there. The bound is on
the norm of the joint velocity [rad/s] (a kinematic run: of the commanded velocity): a NaN or
infinite torque or position reaches the velocity within one step, and a position only grows
through the velocity.
"""

from __future__ import annotations

import time
from functools import partial
from itertools import repeat

import numpy as np

from stack.controllers.base import Controller
from stack.errors import InvalidArgument
from stack.log import RunLog
from stack.reference import Reference, ReferenceArrays
from stack.sim.integrators import INTEGRATORS, STEPS, step_kinematic
from stack.sim.plant import Plant
from stack.task_space import TaskSpace

STATE_BOUND = 1e3  # [rad/s]: a joint velocity norm beyond this means the run diverged
_NONE_YET = object()  # no command computed yet


def time_grid(duration: float, dt: float) -> np.ndarray:
    """t_k = k·dt for k = 0..N with N = round(duration/dt) [s]."""
    if not (dt > 0 and np.isfinite(dt)):
        raise InvalidArgument(f"dt must be a positive time step [s], got {dt}")
    if not (duration > 0 and np.isfinite(duration)):
        raise InvalidArgument(f"duration must be positive [s], got {duration}")
    n = int(round(duration / dt))
    if n < 1:
        raise InvalidArgument(f"duration {duration} s is shorter than one step dt = {dt} s")
    return np.arange(n + 1) * dt


def simulate(
    controller: Controller,
    plant: Plant,
    reference: ReferenceArrays,
    t: np.ndarray,
    q0,
    v0=None,
    *,
    integrator: str = "rk4",
    task: TaskSpace | None = None,
    state_bound: float = STATE_BOUND,
    settings: dict | None = None,
    progress=None,
) -> RunLog:
    """Run the closed loop over the times ``t`` and return its log (see the module docstring)."""
    if integrator not in INTEGRATORS:
        raise InvalidArgument(
            f"unknown integrator {integrator!r}; valid integrators: {', '.join(INTEGRATORS)}"
        )
    robot = plant.robot
    q = robot.check_q(q0, "q0").copy()
    v = np.zeros(robot.nv) if v0 is None else robot.check_v(v0, "v0").copy()
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    kinematic = controller.command == "velocity"
    log = RunLog.allocate(
        t,
        robot.nq,
        robot.nv,
        reference.q,
        torque=not kinematic,
        x_ref=reference.x if task is not None else None,
        dt=dt,
        torque_limit=None if kinematic else plant.torque_limit,
        settings=dict(settings or {}, integrator=integrator, dt=dt),
        task_error=task.error if task is not None and task.kind == "pose" else None,
    )
    controller.reset(dt)
    step = STEPS[integrator]
    model = plant.model
    Q, V, TAU, TAU_CMD = log.q, log.v, log.tau, log.tau_cmd
    n = len(t)
    compute = controller.step  # the chosen backend's compute
    saturate = plant.saturate if plant.torque_limit is not None else None
    limits = plant.enforce_limits if plant.position_limits else None
    q_ref, v_ref, a_ref = reference.q, reference.v, reference.a
    x_ref, dx_ref, ddx_ref = reference.x, reference.dx, reference.ddx
    has_task = x_ref is not None
    bound2 = state_bound * state_bound  # |v|² bound; NaN fails every comparison
    if has_task:
        rows_ref = zip(q_ref, v_ref, a_ref, x_ref, dx_ref, ddx_ref)
    else:
        rows_ref = zip(q_ref, v_ref, a_ref, repeat(None), repeat(None), repeat(None))
    make_ref = partial(tuple.__new__, Reference)  # Reference(*row) without a Python frame
    last = n - 1
    rows = n
    start = time.perf_counter()
    u = _NONE_YET
    k = 0
    try:  # (free while nothing raises: the command's shape is checked only if it fails)
        if kinematic:
            for k, row in enumerate(rows_ref):
                u = compute(t[k], q, v, make_ref(row))
                Q[k] = q
                V[k] = u
                if not u @ u < bound2:
                    rows = _diverged(log, k + 1, t[k], u, "joint velocity command", state_bound)
                    break
                if k == last:
                    break
                q = step_kinematic(model, q, u, dt)
                if progress is not None and k % 256 == 0:
                    progress(k, n)
        else:
            if saturate is None:  # applied = commanded: one array serves both columns
                log.tau = TAU = TAU_CMD
            for k, row in enumerate(rows_ref):
                u = compute(t[k], q, v, make_ref(row))
                Q[k] = q
                V[k] = v
                TAU_CMD[k] = u
                if saturate is None:
                    tau = u
                else:
                    tau = saturate(u)
                    TAU[k] = tau
                if k == last:
                    if not u @ u < np.inf:
                        rows = _diverged(log, k + 1, t[k], u, "torque command", state_bound)
                    break
                q, v = step(plant, q, v, tau, dt)
                if limits is not None:
                    limits(q, v)
                # one check per step: a NaN/inf command or position shows up in the next velocity
                if not v @ v < bound2:
                    if not np.all(np.isfinite(u)):
                        rows = _diverged(log, k + 1, t[k], u, "torque command", state_bound)
                    else:
                        rows = _diverged(
                            log, k + 1, t[k + 1], v, "state (joint velocity)", state_bound
                        )
                    break
                if progress is not None and k % 256 == 0:
                    progress(k, n)
    except (ValueError, TypeError):
        if u is not _NONE_YET and np.shape(u) != (robot.nv,):
            raise InvalidArgument(
                f"the controller's command at t = {t[k]:.6g} s is "
                f"{'None' if u is None else f'of shape {np.shape(u)}'}; expected {robot.nv} "
                f"joint {'velocities' if kinematic else 'torques'}, shape ({robot.nv},)"
            ) from None
        raise
    log.wall_time = time.perf_counter() - start
    if rows < n:
        log.truncate(rows)
    if task is not None and rows:
        data = robot.model.createData()
        for k in range(len(log.t)):
            log.x[k] = task.position_of(robot.model, data, log.q[k])
    return log


def _diverged(
    log: RunLog, rows: int, time_s: float, values: np.ndarray, what: str, bound: float
) -> int:
    if np.any(np.isnan(values)):
        cause = f"{what} is NaN"
    elif np.any(np.isinf(values)):
        cause = f"{what} is infinite"
    else:
        cause = f"{what} left the bound |·| < {bound:g} (norm {np.linalg.norm(values):.3g})"
    log.divergence = {"time": float(time_s), "cause": cause}
    return rows
