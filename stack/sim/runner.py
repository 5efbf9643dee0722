"""The closed loop: controller + plant + integrator + log, one control step at a time.

At step k (t_k = k·dt, k = 0..N, N = round(duration/dt), as the report's ``t = 0:dt:ts``) the
controller sees the state at t_k and the reference at t_k; its command is saturated, logged
and held over [t_k, t_k+1) while the integrator advances the plant. A kinematic controller's
velocity command drives the joints directly (the log's ``v`` holds it).

Divergence. The run stops at the first step whose command or state leaves its bound, keeping
every row up to there: the joint velocity's norm [rad/s] (a kinematic run: the commanded
velocity's) beyond ``state_bound``, or a torque command that is not finite or beyond
:data:`COMMAND_BOUND` [N·m] (checked over each block of steps after it is simulated: no cost
per step; the log is cut at the first such step).

Thinning (``log_every`` N > 1). The run is simulated in blocks of :data:`BLOCK` steps; of each
block the log keeps every N-th step (and the run's last) while the metrics take every step:
the joint and task error norms of every step are kept (8 bytes each), the effort and the
saturated time summed. Memory is then the thinned log, the norms and one block.

Interruption. A KeyboardInterrupt (Ctrl-C, or SIGTERM where the command line turns it into
one) stops the run at the step it is in; :class:`~stack.errors.RunInterrupted` carries the
log of every step done so far (marked ``interrupted``).
"""

from __future__ import annotations

import time
from functools import partial
from itertools import repeat

import numpy as np

from stack.collision.report import Recorder, record_run
from stack.controllers.base import Controller
from stack.errors import ControlFailed, InvalidArgument, RunInterrupted
from stack.model.limits import ExcessMeter
from stack.output.log import RunLog, run_metrics
from stack.reference import Reference, ReferenceArrays
from stack.sim.integrators import INTEGRATORS, step_kinematic, step_of
from stack.sim.plant import Plant
from stack.task_space import TaskSpace

STATE_BOUND = 1e3  # [rad/s]: a joint velocity norm beyond this means the run diverged
COMMAND_BOUND = 1e9  # [N·m]: a torque command beyond this (or not finite) means it diverged
BLOCK = 65536  # steps simulated at once when the log is thinned
_NONE_YET = object()  # no command computed yet


def step_count(duration: float, dt: float) -> int:
    """N = round(duration/dt): the number of steps of a run [-] (raises for bad values)."""
    if not (dt > 0 and np.isfinite(dt)):
        raise InvalidArgument(f"dt must be a positive time step [s], got {dt}")
    if not (duration > 0 and np.isfinite(duration)):
        raise InvalidArgument(f"duration must be positive [s], got {duration}")
    n = int(round(duration / dt))
    if n < 1:
        raise InvalidArgument(f"duration {duration} s is shorter than one step dt = {dt} s")
    return n


def time_grid(duration: float, dt: float) -> np.ndarray:
    """t_k = k·dt for k = 0..N with N = round(duration/dt) [s]."""
    return np.arange(step_count(duration, dt) + 1) * dt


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
    log_every: int = 1,
    journal=None,
) -> RunLog:
    """Run the closed loop over the times ``t`` and return its log (see the module docstring).

    ``journal`` (a :class:`~stack.output.journal.Journal` of these times; whole logs only):
    the log's q, v and tau_cmd rows are written into its files as the run goes, and copied
    into memory at the end.

    Raises RunInterrupted (a KeyboardInterrupt) with the log of the steps done when
    interrupted.
    """
    if integrator not in INTEGRATORS:
        raise InvalidArgument(
            f"unknown integrator {integrator!r}; valid integrators: {', '.join(INTEGRATORS)}"
        )
    if int(log_every) != log_every or log_every < 1:
        raise InvalidArgument(f"log_every takes a whole number ≥ 1, got {log_every}")
    robot = plant.robot
    q = robot.check_q(q0, "q0").copy()
    v = np.zeros(robot.nv) if v0 is None else robot.check_v(v0, "v0").copy()
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    loop = _Loop(controller, plant, reference, t, integrator, state_bound, progress)
    controller.reset(dt)
    settings = dict(settings or {}, integrator=integrator, dt=dt)
    task_error = task.error if task is not None and task.kind == "pose" else None
    if log_every == 1:
        log = RunLog.allocate(t, robot.nq, robot.nv, reference.q, torque=not loop.kinematic,
                              x_ref=reference.x if task is not None else None, dt=dt,
                              torque_limit=loop.limit, settings=settings,
                              task_error=task_error, limits=plant.limits,
                              joint_names=velocity_names(robot.model))
        if journal is not None:  # the rows on disk as they are written
            for name, array in journal.arrays.items():
                setattr(log, name, array)
        if not loop.kinematic and loop.saturate is None:
            log.tau = log.tau_cmd  # applied = commanded: one array serves both columns
        start = time.perf_counter()
        rows, divergence, stop, q, v = loop.run(0, len(t), log.q, log.v, log.tau, log.tau_cmd,
                                                q, v)
        log.wall_time = time.perf_counter() - start
        if journal is not None:  # the log's own copies (the journal is removed after the save)
            for name in journal.arrays:
                setattr(log, name, np.array(getattr(log, name)))
            if not loop.kinematic and loop.saturate is None:
                log.tau = log.tau_cmd
        log.divergence = divergence
        if rows < len(t):
            log.truncate(rows)
        _task_positions(task, robot, log)
        record_run(getattr(plant, "collision", None), log)  # d_min at every step
    else:
        log, stop = _simulate_thinned(loop, task, robot, q, v, int(log_every), settings,
                                      task_error)
    diagnostics = getattr(controller, "diagnostics", None)
    if diagnostics is not None:  # a law's own per-step record (a QP law's solver state)
        log.diagnostics = diagnostics()
        log.diagnostics_summary = controller.diagnostics_summary()
        log.diagnostics_name = getattr(controller, "diagnostics_name", "solver")
    if stop is not None:
        reached = float(log.t[-1]) if len(log.t) else 0.0
        log.interrupted = {"time": reached, "duration": float(t[-1])}
        raise RunInterrupted(log) from stop
    return log


class _Loop:
    """What the per-step loop reads, bound once; :meth:`run` steps a range of k."""

    def __init__(self, controller, plant, reference, t, integrator, state_bound, progress):
        self.robot = plant.robot
        self.kinematic = controller.command == "velocity"
        self.compute = controller.step  # the chosen backend's compute
        self.step = step_of(plant, integrator)
        self.plant, self.model, self.t, self.progress = plant, plant.model, t, progress
        self.limit = None if self.kinematic else plant.torque_limit
        self.saturate = plant.saturate if plant.torque_limit is not None else None
        self.limits = plant.enforce_limits if plant.position_limits else None
        self.reference = reference
        self.state_bound = state_bound
        self.dt = float(t[1] - t[0]) if len(t) > 1 else 0.0

    def rows(self, k0: int, k1: int):
        r = self.reference
        if r.x is not None:
            return zip(r.q[k0:k1], r.v[k0:k1], r.a[k0:k1], r.x[k0:k1], r.dx[k0:k1],
                       r.ddx[k0:k1])
        return zip(r.q[k0:k1], r.v[k0:k1], r.a[k0:k1], repeat(None), repeat(None), repeat(None))

    def run(self, k0, k1, Q, V, TAU, TAU_CMD, q, v):
        """Steps k0..k1−1 into rows 0..k1−k0−1 of the buffers, from state (q, v).

        Returns (rows filled, divergence or None, the KeyboardInterrupt that stopped it or
        None, q, v after the last step).
        """
        t, dt, model, plant, compute, step = self.t, self.dt, self.model, self.plant, \
            self.compute, self.step
        saturate, limits, progress = self.saturate, self.limits, self.progress
        bound2 = self.state_bound * self.state_bound  # |v|² bound; NaN fails every comparison
        make_ref = partial(tuple.__new__, Reference)  # Reference(*row) without a Python frame
        n, last = len(t), len(t) - 1
        rows, divergence, stop = k1 - k0, None, None
        u, k = _NONE_YET, k0
        try:  # (free while nothing raises: the command's shape is checked only if it fails)
            if self.kinematic:
                for k, row in enumerate(self.rows(k0, k1), start=k0):
                    i = k - k0
                    u = compute(t[k], q, v, make_ref(row))
                    Q[i] = q
                    V[i] = u
                    if not u @ u < bound2:
                        rows, divergence = i + 1, self.diverged(t[k], u,
                                                                "joint velocity command")
                        break
                    if k == last:
                        break
                    q = step_kinematic(model, q, u, dt)
                    if progress is not None and k % 256 == 0:
                        progress(k, n)
            else:
                for k, row in enumerate(self.rows(k0, k1), start=k0):
                    i = k - k0
                    u = compute(t[k], q, v, make_ref(row))
                    Q[i] = q
                    V[i] = v
                    TAU_CMD[i] = u
                    if saturate is None:
                        tau = u
                    else:
                        tau = saturate(u)
                        TAU[i] = tau
                    if k == last:
                        break
                    q, v = step(plant, q, v, tau, dt)
                    if limits is not None:
                        limits(q, v)
                    # one check per step: a NaN/inf command or position shows up in the next
                    # velocity
                    if not v @ v < bound2:
                        rows = i + 1
                        if not np.all(np.isfinite(u)):
                            divergence = self.diverged(t[k], u, "torque command")
                        else:
                            divergence = self.diverged(t[k + 1], v, "state (joint velocity)")
                        break
                    if progress is not None and k % 256 == 0:
                        progress(k, n)
                rows, divergence = self.commands_in_bound(k0, rows, divergence, TAU_CMD)
        except KeyboardInterrupt as exc:  # the rows before step k are whole
            rows, stop = k - k0, exc
        except ControlFailed as exc:  # no command at step k: the run ends before it
            rows, divergence = k - k0, {"time": float(t[k]), "cause": exc.cause}
        except (ValueError, TypeError):
            if u is _NONE_YET:
                raise
            expected = (f"expected {self.robot.nv} joint "
                        f"{'velocities' if self.kinematic else 'torques'}, a numpy array of "
                        f"shape ({self.robot.nv},)")
            if u is None or np.shape(u) != (self.robot.nv,):
                raise InvalidArgument(
                    f"the controller's command at t = {t[k]:.6g} s is "
                    f"{'None' if u is None else f'of shape {np.shape(u)}'}; {expected}"
                ) from None
            if not isinstance(u, np.ndarray) or u.dtype.kind != "f":
                what = (f"a {type(u).__name__}" if not isinstance(u, np.ndarray) else
                        f"an array of {u.dtype} values")
                raise InvalidArgument(f"the controller's command at t = {t[k]:.6g} s is "
                                      f"{what}; {expected}") from None
            raise
        return rows, divergence, stop, q, v

    def commands_in_bound(self, k0, rows, divergence, TAU_CMD):
        """Cut the block at its first torque command that is not finite or beyond
        COMMAND_BOUND (an earlier cause than a divergence found by the velocity check)."""
        for lo in range(0, rows, 256):  # in small slices: no copy of the whole block
            with np.errstate(invalid="ignore"):
                peak = np.abs(TAU_CMD[lo:min(rows, lo + 256)]).max(axis=1, initial=0.0)
            bad = np.flatnonzero(~(peak <= COMMAND_BOUND))
            if len(bad):
                break
        else:
            return rows, divergence
        i = lo + int(bad[0])
        u = TAU_CMD[i]
        if not np.all(np.isfinite(u)):
            return i + 1, self.diverged(self.t[k0 + i], u, "torque command")
        return i + 1, {"time": float(self.t[k0 + i]),
                       "cause": f"torque command left the bound |τ| < {COMMAND_BOUND:g} N·m "
                                f"(largest {np.abs(u).max():.3g} N·m)"}

    def diverged(self, time_s: float, values: np.ndarray, what: str) -> dict:
        if np.any(np.isnan(values)):
            cause = f"{what} is NaN"
        elif np.any(np.isinf(values)):
            cause = f"{what} is infinite"
        else:
            cause = (f"{what} left the bound |·| < {self.state_bound:g} "
                     f"(norm {np.linalg.norm(values):.3g})")
        return {"time": float(time_s), "cause": cause}


def velocity_names(model) -> list[str]:
    """The joint of each velocity: its name, or ``name[k]`` for a joint of several."""
    out = []
    for j in range(1, model.njoints):
        nv = model.nvs[j]
        out += [model.names[j]] if nv == 1 else [f"{model.names[j]}[{k}]" for k in range(nv)]
    return out


def _task_positions(task, robot, log: RunLog) -> None:
    """The end effector's task position of every logged row, by forward kinematics."""
    if task is None or not len(log.t):
        return
    data = robot.model.createData()
    for k in range(len(log.t)):
        log.x[k] = task.position_of(robot.model, data, log.q[k])


def _simulate_thinned(loop: _Loop, task, robot, q, v, every: int, settings, task_error):
    """The run in blocks, keeping every ``every``-th row (and the last) and the metrics of
    every step (see the module docstring). Returns (log, the interrupt that stopped it)."""
    t, reference, n = loop.t, loop.reference, len(loop.t)
    nq, nv, kinematic = robot.nq, robot.nv, loop.kinematic
    m = reference.x.shape[1] if task is not None else 0
    keep = np.zeros(n, dtype=bool)
    keep[::every] = True
    keep[-1] = True
    kept = {name: [] for name in ("q", "v", "tau", "tau_cmd", "x")}
    joint_norm, task_norm = np.empty(n), np.empty(n) if m else None
    effort, saturated, done = 0.0, 0, 0
    names = velocity_names(robot.model)
    excess = ExcessMeter(loop.plant.limits, loop.dt, names)
    collision = getattr(loop.plant, "collision", None)
    recorder, kept_collision = (None if collision is None else Recorder(collision)), []
    divergence = stop = None
    wall = 0.0
    for k0 in range(0, n, BLOCK):
        k1 = min(n, k0 + BLOCK)
        size = k1 - k0
        block = RunLog.allocate(t[k0:k1], nq, nv, reference.q[k0:k1], torque=not kinematic,
                                x_ref=None if not m else reference.x[k0:k1], dt=loop.dt,
                                torque_limit=loop.limit, task_error=task_error)
        if not kinematic and loop.saturate is None:
            block.tau = block.tau_cmd
        start = time.perf_counter()
        rows, divergence, stop, q, v = loop.run(k0, k1, block.q, block.v, block.tau,
                                                block.tau_cmd, q, v)
        wall += time.perf_counter() - start
        if rows < size:
            block.truncate(rows)
        _task_positions(task, robot, block)
        record = recorder.add(block.t, block.q) if recorder is not None else None
        span = slice(k0, k0 + rows)
        joint_norm[span] = np.linalg.norm(block.q_ref - block.q, axis=1)
        if m:
            task_norm[span] = np.linalg.norm(block.task_errors(), axis=1)
        tau_held = None
        if not kinematic:
            # held torques: every row but a complete run's last (computed at t_N, never applied)
            held = rows if (divergence is not None or stop is not None or k1 < n) else rows - 1
            tau, tau_cmd = block.tau[:held], block.tau_cmd[:held]
            tau_held = tau_cmd
            finite = np.all(np.isfinite(tau), axis=1)
            effort += float(np.sum(tau[finite] ** 2) * loop.dt)
            if loop.limit is not None:
                saturated += int(np.count_nonzero(np.any(np.abs(tau_cmd) > loop.limit, axis=1)))
        excess.add(block.q, block.v, tau_held)
        rows_kept = keep[span].copy()
        if rows and (divergence is not None or stop is not None):
            rows_kept[-1] = True  # the last step done is kept, as a complete run's last
        for name in kept:
            value = getattr(block, name)
            if value is not None:
                kept[name].append(value[rows_kept])
        if record is not None:
            kept_collision.append({k: v[rows_kept] for k, v in record.items()})
        done = k0 + rows
        if divergence is not None or stop is not None:
            break
    rows_all = np.flatnonzero(keep[:done])
    if done and (not len(rows_all) or rows_all[-1] != done - 1):
        rows_all = np.append(rows_all, done - 1)  # the last step done (cut short)
    arrays = {name: np.concatenate(parts) if parts else None for name, parts in kept.items()}
    log = RunLog(t=t[rows_all], q=arrays["q"], v=arrays["v"], q_ref=reference.q[rows_all],
                 tau=arrays["tau"] if not kinematic else None,
                 tau_cmd=arrays["tau_cmd"] if not kinematic else None,
                 x=arrays["x"] if m else None, x_ref=reference.x[rows_all] if m else None,
                 dt=loop.dt, torque_limit=loop.limit, task_error=task_error,
                 divergence=divergence, wall_time=wall, limits=loop.plant.limits,
                 joint_names=names)
    log.full_metrics = run_metrics(t[:done], joint_norm[:done],
                                   None if not m else task_norm[:done], effort,
                                   saturated * loop.dt, divergence is not None,
                                   kinematic=kinematic, limits=excess.result())
    if recorder is not None:
        log.full_metrics["collision"] = recorder.metrics(loop.dt)
        if kept_collision:
            log.extra = {k: np.concatenate([p[k] for p in kept_collision])
                         for k in kept_collision[0]}
    log.settings = dict(settings, log_every=every, logged_rows=int(len(rows_all)), steps=done)
    return log, stop
