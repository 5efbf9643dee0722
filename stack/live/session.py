"""A live run: the closed loop stepped on demand while its target, gains and pushes change.

:class:`LiveSession` owns one built scenario (:func:`stack.scenario.build`): the controller,
the plant and the integrator of ``track.py``. It steps the loop one control period at a time
(:meth:`LiveSession.advance_to` a simulated time; the pacing to the wall clock is the caller's,
:mod:`stack.live.driver`), and takes the commands of a page between steps:

* :meth:`set_target` — a new target: end-effector task coordinates [m] (task space) or joint
  positions [rad] (joint space). A task target becomes a joint target by inverse kinematics
  from the current one (:func:`stack.kinematics.ik_dls`); a target that cannot be reached, or
  whose joints lie outside the position limits, is refused (the event says why) and the old
  one kept. The reference then goes there by jerk-limited time-optimal motion
  (:class:`~stack.trajectories.online.RuckigTrajectory` retargeted from its own state: q, v
  and a stay continuous, never a step) under the run's joint velocity limits,
  :data:`ACCELERATION` and :data:`JERK_LIMIT`; where a task space is used its reference is the exact
  image of the joint one (x(q_d), J v_d, J a_d + J̇ v_d).
* :meth:`set_gain` — one gain, as a scalar on every axis (the law's ``set_gains``: refused
  when it is not positive).
* :meth:`push` — the external force ``push_force`` [N] (world frame) at the end-effector frame
  for ``push_duration`` [s]: the plant gets τ_ext = J_lin(q)ᵀ f (the frame's world-aligned
  linear Jacobian at the start of each step, held over it); the controller does not know it.
* :meth:`set_obstacle` — a world obstacle's new centre [m] (:mod:`stack.live.obstacles`: the
  plant's distance report and a QP law's collision rows use it from the next step); refused
  when it would overlap the arm's base.
* :meth:`pause` / :meth:`resume` (the caller stops stepping) and :meth:`reset` (back to the
  start state, the home target and the obstacles' start positions, the law's internal state
  cleared; the time goes on).

Every step is kept (the log of :meth:`log`: ``track.py``'s columns plus ``target1..m``, each
gain's diagonal ``kp1..kpn``, and ``f_ext1..3`` [N]; in a run with collision checks also
``d_min``, ``d_min_pair``, ``d_witness1..6`` and ``obstacle_position1..3n``, and
``metrics.collision``), and every command is an event (time, kind, name, value, accepted,
note) in ``summary.json``'s ``interactive`` record.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from stack.errors import ControlFailed, InvalidArgument, NotConverged, Unreachable
from stack.kinematics import ik_dls, reach
from stack.live.obstacles import LiveObstacles
from stack.output.log import RunLog
from stack.reference import Reference
from stack.sim.integrators import step_kinematic, step_of
from stack.sim.runner import STATE_BOUND
from stack.trajectories.online import RuckigTrajectory

__all__ = ["ACCELERATION", "Event", "LiveSession", "default_push_force"]

ACCELERATION = 10.0  # the live reference's joint acceleration limit [rad/s²]
JERK_LIMIT = 1000.0  # its jerk limit [rad/s³]: the acceleration limit in 10 ms, so a slider
# moves the arm at once (a Franka arm's joints allow 7500 rad/s³; the waypoint timing's 100
# took 20 ms to move the end effector 0.1 mm)
SPEED_CAP = 3.0  # its joint speed never exceeds this [rad/s], nor the joint's own limit
PUSH_DURATION = 0.1  # [s]
IK_TOL = 1e-9  # a task target is reached by IK to this [m]


@dataclass
class Event:
    """One command of the page: when [s of simulated time], what, and whether it was taken."""

    t: float
    kind: str  # "target", "gain", "push", "obstacle", "pause", "resume", "reset"
    name: str
    value: object
    accepted: bool = True
    note: str = ""


def default_push_force(robot) -> np.ndarray:
    """The push [N], world frame: a fifth of the arm's weight, downwards (−z, in every
    planar arm's plane), at least 1 N."""
    mass = sum(robot.model.inertias[j].mass for j in range(1, robot.model.njoints))
    return np.array([0.0, 0.0, -max(1.0, 0.2 * 9.81 * mass)])


class LiveReference:
    """The joint reference toward the current joint target, and its exact task image."""

    def __init__(self, robot, task, q_start, v_max):
        self.robot, self.task = robot, task
        speed = np.where(np.isfinite(v_max), np.minimum(v_max, SPEED_CAP), SPEED_CAP)
        self.trajectory = RuckigTrajectory(q_start, [q_start], speed, ACCELERATION, JERK_LIMIT)
        self.q_target = np.array(q_start, dtype=float)
        self._data = robot.model.createData()

    def retarget(self, t: float, q_target) -> None:
        self.trajectory.retarget(t, q_target)
        self.q_target = np.array(q_target, dtype=float)

    def at(self, t: float) -> Reference:
        q, v, a = (np.asarray(x, dtype=float) for x in self.trajectory.state(t))
        if self.task is None:
            return Reference(q, v, a)
        st = self.task.evaluate(self.robot.model, self._data, q, v)
        return Reference(q, v, a, st.x.copy(), st.dx.copy(), st.J @ a + st.dJ_v)


class LiveSession:
    """The closed loop of a built scenario, stepped on demand (see the module docstring).

    Parameters
    ----------
    setup : a :class:`stack.scenario.Setup` (its reference is not used: the live one is).
    push_force : the push [N], world frame (default :func:`default_push_force`).
    push_duration : how long a push lasts [s].
    q0 : the start [rad] (default the arm's home); the target starts at home (its end
        effector in task space) whatever the start.
    """

    def __init__(self, setup, *, push_force=None, push_duration: float = PUSH_DURATION,
                 q0=None):
        self.setup = setup
        self.robot, self.controller, self.plant = setup.robot, setup.controller, setup.plant
        self.dt = float(setup.scenario.dt)
        self.kinematic = self.controller.command == "velocity"
        self.task = setup.task
        self.space = "task" if setup.scenario.space == "task" and self.task is not None \
            else "joint"
        if self.space == "task" and self.task.kind == "pose":
            raise InvalidArgument(
                "an interactive run moves an end-effector position; the pose task has no "
                "slider for its orientation: give --task position (or planar)"
            )
        self._step = step_of(setup.plant, setup.scenario.integrator)
        self.push_force = (default_push_force(self.robot) if push_force is None
                           else np.asarray(push_force, dtype=float).reshape(3))
        if not np.all(np.isfinite(self.push_force)):
            raise InvalidArgument(f"the push force must be 3 finite values [N], got "
                                  f"{self.push_force}")
        if not push_duration > 0:
            raise InvalidArgument(f"the push duration must be positive [s], got {push_duration}")
        self.push_duration = float(push_duration)
        self.q_start = self.robot.home.copy() if q0 is None else self.robot.check_q(q0, "q0")
        self.limits = self.plant.limits
        self.events: list[Event] = []
        self._data = self.robot.model.createData()
        self._rows: list[tuple] = []
        self.t = 0.0
        self.k = 0
        self.paused = False
        self.divergence: dict | None = None
        collision = getattr(self.plant, "collision", None)
        self.obstacles = None if collision is None else LiveObstacles(collision, self.robot)
        self._start_state()

    # ------------------------------------------------------------- state
    def _start_state(self) -> None:
        self.q = self.q_start.copy()
        self.v = np.zeros(self.robot.nv)
        self.controller.reset(self.dt)
        self.reference = LiveReference(self.robot, self.task if self.space == "task" or
                                       self.controller.space == "task" else None,
                                       self.robot.home, self.limits.v_max)
        if hasattr(self.controller, "follow"):  # a law that plans ahead reads the live target
            self.controller.follow(self.reference.at)
        self._set_target(self.home_target(), self.robot.home)
        self._push_until = -np.inf
        self._gains_row()
        if self.obstacles is not None:
            self.obstacles.reset()

    def home_target(self) -> np.ndarray:
        """The home pose's end-effector task coordinates [m], or the home joints [rad]."""
        if self.space == "task":
            return self.task.x(self.robot.home).copy()
        return self.robot.home.copy()

    def target_range(self) -> tuple[np.ndarray, np.ndarray]:
        """Slider bounds: each joint's position limits (clipped to home ± π) [rad]; in task
        space a box about the home end effector, half a side 0.3 × the arm's reach [m]
        (:func:`stack.kinematics.reach`; a corner may be out of reach: it is refused)."""
        if self.space == "joint":
            home = self.robot.home
            lo = np.maximum(self.limits.q_min, home - np.pi)
            hi = np.minimum(self.limits.q_max, home + np.pi)
            return lo, hi
        half = 0.3 * reach(self.task)[1]
        x0 = self.home_target()
        return x0 - half, x0 + half

    @property
    def ee_position(self) -> np.ndarray:
        """The end-effector frame's world position at the current state [m]."""
        pin.forwardKinematics(self.robot.model, self._data, self.q)
        return pin.updateFramePlacement(self.robot.model, self._data,
                                        self.robot.ee_frame_id).translation.copy()

    def gain(self, name: str) -> float:
        """A gain as one number: the mean of its diagonal."""
        return float(np.mean(np.diag(getattr(self.controller, name))))

    # ------------------------------------------------------------- commands
    def _event(self, kind, name, value, accepted=True, note="") -> Event:
        event = Event(float(self.t), kind, name, value, accepted, note)
        self.events.append(event)
        return event

    def set_target(self, values) -> Event:
        """Move the target (task coordinates [m] or joints [rad]); refused when unreachable or
        outside the joint limits (the target is then unchanged)."""
        values = np.asarray(values, dtype=float).reshape(-1)
        size = len(self.target)
        if values.shape != (size,) or not np.all(np.isfinite(values)):
            return self._event("target", "target", values.tolist(), False,
                               f"a target takes {size} finite values")
        if self.space == "task":
            q_target = self._ik(values)
            if q_target is None:
                return self._event("target", "target", values.tolist(), False,
                                   "unreachable: no joint configuration inside the joint "
                                   "limits puts the end effector there; the target is "
                                   "unchanged")
        else:
            q_target = values
        outside = self.limits.outside(q_target) if self.robot.nq == self.robot.nv else []
        if len(outside):
            names = ", ".join(self.robot.joint_names[i] for i in outside)
            return self._event("target", "target", values.tolist(), False,
                               f"outside the position limits of {names}; unchanged")
        self.reference.retarget(self.t, q_target)
        self._set_target(values, q_target)
        return self._event("target", "target", values.tolist())

    def _set_target(self, values, q_target) -> None:
        """The target, and its world point [m] (the end effector at the joint target)."""
        self.target = np.array(values, dtype=float)
        pin.forwardKinematics(self.robot.model, self._data, q_target)
        self.target_world = pin.updateFramePlacement(self.robot.model, self._data,
                                                     self.robot.ee_frame_id).translation.copy()

    def _gains_row(self) -> None:
        """Every gain's diagonal in one row, as the log records them (kept until they change)."""
        self._gains = np.concatenate([np.zeros(0)] + [np.diag(getattr(self.controller, g))
                                                      for g in self.controller.gain_names])

    def _ik(self, x) -> np.ndarray | None:
        seed = self.reference.q_target
        for restarts in (0, 8):
            try:
                return ik_dls(self.task, x, seed, tol=IK_TOL, restarts=restarts)
            except (NotConverged, Unreachable):  # (Unreachable: only outside the limits)
                continue
        return None

    def set_gain(self, name: str, value: float) -> Event:
        """Set gain ``name`` to ``value`` on every axis; refused when the law rejects it."""
        if name not in self.controller.gain_names:
            return self._event("gain", name, value, False,
                               f"the law's gains are {', '.join(self.controller.gain_names)}")
        try:
            self.controller.set_gains(**{name: float(value)})
        except (InvalidArgument, TypeError, ValueError) as exc:
            return self._event("gain", name, value, False, str(exc))
        self._gains_row()
        return self._event("gain", name, float(value))

    def push(self) -> Event:
        """Apply ``push_force`` at the end effector for ``push_duration`` from now."""
        if self.kinematic:
            return self._event("push", "push", self.push_force.tolist(), False,
                               "a kinematic law drives the joint velocities: there are no "
                               "dynamics to push")
        self._push_until = self.t + self.push_duration - 1e-12
        return self._event("push", "push", self.push_force.tolist())

    def set_obstacle(self, index: int, position) -> Event:
        """Move obstacle ``index`` to ``position`` [m, world]; refused when it would overlap
        the arm's base (it then stays)."""
        if self.obstacles is None or not 0 <= index < len(self.obstacles.names):
            return self._event("obstacle", str(index), None, False, "no such obstacle")
        value = np.asarray(position, dtype=float).reshape(-1).tolist()
        note = self.obstacles.move(index, position)
        return self._event("obstacle", self.obstacles.names[index], value, not note, note)

    def pause(self) -> Event:
        self.paused = True
        return self._event("pause", "pause", None)

    def resume(self) -> Event:
        self.paused = False
        return self._event("resume", "resume", None)

    def reset(self) -> Event:
        """Back to the start state and the home target; the law's state cleared."""
        self._start_state()
        return self._event("reset", "reset", None)

    # ------------------------------------------------------------- time
    def advance_to(self, t_sim: float, max_steps: int | None = None) -> int:
        """Step until the simulated time reaches ``t_sim`` [s] (at most ``max_steps``);
        returns the steps done. Nothing happens while paused or after a divergence."""
        done = 0
        while (not self.paused and self.divergence is None and self.t + self.dt <= t_sim + 1e-12
               and (max_steps is None or done < max_steps)):
            self.step()
            done += 1
        return done

    def step(self) -> None:
        """One control period: command at t, record the row, advance the plant to t + dt."""
        q, v, t = self.q, self.v, self.t
        ref = self.reference.at(t)
        try:
            u = np.asarray(self.controller.step(t, q, v, ref), dtype=float)
        except ControlFailed as exc:
            self.divergence = {"time": t, "cause": exc.cause}
            return
        force = self.push_force if t < self._push_until else np.zeros(3)
        gains = self._gains
        if self.obstacles is not None:
            self.obstacles.record(q)  # the plant's report at this row's q
        x = self.task.position_of(self.robot.model, self._data, q) if self.task else None
        if self.kinematic:
            tau = None
            self._rows.append((t, q, u, None, None, ref, x, self.target, gains, force))
            q_next, v_next = step_kinematic(self.robot.model, q, u, self.dt), u
        else:
            tau = self.plant.saturate(u)
            applied = tau
            if force.any():
                applied = tau + self._push_torque(q, force)
            self._rows.append((t, q, v, tau, u, ref, x, self.target, gains, force))
            q_next, v_next = self._step(self.plant, q, v, applied, self.dt)
            if self.plant.position_limits:
                self.plant.enforce_limits(q_next, v_next)
        if not v_next @ v_next < STATE_BOUND * STATE_BOUND:
            self.divergence = {"time": t + self.dt,
                               "cause": f"joint velocity left |v| < {STATE_BOUND:g} rad/s"}
        self.q, self.v = q_next, v_next
        self.k += 1
        self.t = self.k * self.dt

    def _push_torque(self, q, force) -> np.ndarray:
        model, data = self.robot.model, self._data
        J = pin.computeFrameJacobian(model, data, q, self.robot.ee_frame_id,
                                     pin.LOCAL_WORLD_ALIGNED)
        return J[:3].T @ force

    @property
    def saturated(self) -> int:
        """How many joints' last command exceeded the torque limit."""
        if not self._rows or self.kinematic or self.plant.torque_limit is None:
            return 0
        u = self._rows[-1][4]
        return int(np.count_nonzero(np.abs(u) > self.plant.torque_limit))

    @property
    def tracking_error(self) -> float:
        """|reference − actual| at the last step: task [m] in task space, else joint [rad]."""
        if not self._rows:
            return 0.0
        row = self._rows[-1]
        ref = row[5]
        if self.space == "task":
            return float(np.linalg.norm(ref.x - row[6]))
        return float(np.linalg.norm(ref.q - row[1]))

    # ------------------------------------------------------------- the record
    @property
    def steps(self) -> int:
        return len(self._rows)

    def log(self, record: dict | None = None) -> RunLog:
        """Every step so far as a :class:`RunLog` (``track.py``'s files), with the target, the
        gains and the push force as extra columns and ``record`` (the pacing's figures) plus
        the events as ``summary.json``'s ``interactive``."""
        rows = self._rows
        if not rows:
            raise InvalidArgument("the session ran no step: nothing to save")
        col = list(zip(*rows))
        refs = col[5]
        uses_task = self.task is not None
        log = RunLog(
            t=np.array(col[0]), q=np.array(col[1]), v=np.array(col[2]),
            q_ref=np.array([r.q for r in refs]),
            tau=None if self.kinematic else np.array(col[3]),
            tau_cmd=None if self.kinematic else np.array(col[4]),
            x=np.array(col[6]) if uses_task else None,
            x_ref=(np.array([r.x if r.x is not None else self.task.x(r.q) for r in refs])
                   if uses_task else None),
            dt=self.dt, torque_limit=None if self.kinematic else self.plant.torque_limit,
            settings=dict(self.setup.settings, integrator=self.setup.scenario.integrator,
                          dt=self.dt, interactive=True),
            task_error=(self.task.error if uses_task and self.task.kind == "pose" else None),
            divergence=self.divergence, limits=self.plant.limits,
        )
        gains = np.array(col[8])
        extra = {"target": np.array(col[7])}
        at = 0
        for name in self.controller.gain_names:
            n = np.diag(getattr(self.controller, name)).size
            extra[name] = gains[:, at:at + n]
            at += n
        extra["f_ext"] = np.array(col[9])
        if self.obstacles is not None:
            columns = self.obstacles.columns(len(rows))
            extra.update(columns)
            log.collision = self.obstacles.metrics(log.t, columns, self.dt)
        log.extra = extra
        log.extra_summary = {"interactive": dict(record or {}, space=self.space,
                                                 push_force=self.push_force.tolist(),
                                                 push_duration=self.push_duration,
                                                 events=[asdict(e) for e in self.events])}
        return log

