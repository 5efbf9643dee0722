"""A run's reference: one step's sample (:class:`Reference`, what a controller reads) and the
whole run's, sampled up front at every control time (:class:`ReferenceArrays`).

A joint trajectory gives q, v, a; where a task space is used, x = x(q_d), ẋ = J v_d and
ẍ = J a_d + J̇ v_d follow exactly. A task trajectory gives x, ẋ, ẍ; the joint part comes from
inverse kinematics at every sample (analytic 2R IK with a fixed elbow for the planar 2-link
arms, damped least squares continued from the previous sample otherwise), with
v_d = J⁺ẋ_d and a_d = J⁺(ẍ_d − J̇ v_d). An unreachable sample raises Unreachable naming its time.

The joint path is kept inside the joint position limits by :func:`stack.kinematics.into_limits`
(the rule of every IK result): continuous along the run (no 2π jumps) and, among the 2πk
shifts of each revolute joint that keep every sample inside its limits, the one nearest the
seed (home) at the start. The damped IK starts from one of the first sample's solutions inside
the limits, the one continued from the seed first, then the others nearest the seed: the
first whose continued path stays inside them (a redundant arm's self-motion depends on where
it starts). A path that leaves a joint's limits
anywhere in the run, not only at its start, raises Unreachable naming the joint, the time, the
angle and the limits, before the run.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from stack.errors import InvalidArgument, NotConverged, Unreachable
from stack.kinematics import TwoLinkGeometry, ik_dls, ik_solutions, into_limits, reach
from stack.task_space import TaskSpace, damped_pinv
from stack.trajectories import Trajectory

SPACES = ("joint", "task")  # the two parts of a reference, and the spaces laws work in
START_TRIES = 4  # random starts for the first sample's IK solutions (besides the seed)
PATH_TRIES = 3  # of those solutions, nearest the seed first, how many are continued


class Reference(NamedTuple):
    """The reference at one control step, what a controller reads; unused fields may be None.

    q, v, a : joint position [rad], velocity [rad/s], acceleration [rad/s²].
    x, dx, ddx : task position [m], velocity [m/s], acceleration [m/s²] (a pose: [m, rad]).
    """

    q: np.ndarray | None = None
    v: np.ndarray | None = None
    a: np.ndarray | None = None
    x: np.ndarray | None = None
    dx: np.ndarray | None = None
    ddx: np.ndarray | None = None


class ReferenceArrays(NamedTuple):
    """Reference rows, one per control step; task fields None when no task space is used."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    x: np.ndarray | None = None
    dx: np.ndarray | None = None
    ddx: np.ndarray | None = None

    def at(self, k: int) -> Reference:
        if self.x is None:
            return Reference(self.q[k], self.v[k], self.a[k])
        return Reference(self.q[k], self.v[k], self.a[k], self.x[k], self.dx[k], self.ddx[k])


def joint_from_task(
    task: TaskSpace, t: np.ndarray, x, dx, ddx, *, elbow: int = 1, q_seed=None, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint reference (q, v, a) for a sampled task reference; see the module docstring.

    The 2R IK is solved for every sample at once, the damped IK warm-started from the previous
    sample; J⁺ of every sample is one stacked inversion, and Pinocchio gives J and J̇ v in two
    kinematics passes per sample.
    """
    robot = task.robot
    model, data = robot.model, robot.model.createData()
    n = len(t)
    try:
        geometry = TwoLinkGeometry.from_task(task)
    except InvalidArgument:
        geometry = None
    q_start = robot.home if q_seed is None else robot.check_q(q_seed, "q_seed")
    if geometry is not None:
        try:
            q = geometry.ik_many(x, elbow)
        except Unreachable as exc:
            raise Unreachable(
                f"task reference unreachable at t = {t[exc.index]:.6g} s: {exc}"
            ) from None
    elif n:
        q = _dls_path(task, t, x, q_start, seed)
    if geometry is not None and n:  # continuous, inside the limits at every sample
        q = into_limits(model, q, q_start, t)
    zero = np.zeros(robot.nv)
    J = np.stack([task.evaluate(model, data, q[k], zero).J for k in range(n)])
    J_pinv = damped_pinv(J)
    v = np.einsum("kij,kj->ki", J_pinv, dx)
    drift = np.stack([task.evaluate(model, data, q[k], v[k]).dJ_v for k in range(n)])
    a = np.einsum("kij,kj->ki", J_pinv, ddx - drift)
    return q, v, a


def _dls_path(task: TaskSpace, t: np.ndarray, x: np.ndarray, q_start: np.ndarray, seed: int
              ) -> np.ndarray:
    """The damped IK of every sample, each continued from the previous one, from a start
    inside the limits: the IK solutions of the first sample (:func:`ik_solutions`: the one
    continued from ``q_start`` first, then the others nearest it) are tried in turn, up to
    PATH_TRIES, and the first whose continued path stays inside the limits
    (:func:`into_limits`) is kept; else the first one's failure is raised."""
    robot = task.robot
    tol = 1e-11 * reach(task)[1]  # [m]: relative to the arm's size
    try:
        starts = ik_solutions(task, x[0], q_start, starts=START_TRIES, tol=tol, seed=seed)
    except (Unreachable, NotConverged) as exc:
        raise Unreachable(f"task reference unreachable at t = {t[0]:.6g} s: {exc}") from None
    first = None
    for q_prev in starts[:PATH_TRIES]:
        q = np.empty((len(t), robot.nq))
        q[0] = q_prev
        try:
            for k in range(1, len(t)):
                try:
                    q_prev = q[k] = ik_dls(task, x[k], q_prev, tol=tol, restarts=0,
                                           within_limits=False)
                except (Unreachable, NotConverged) as exc:
                    raise Unreachable(
                        f"task reference unreachable at t = {t[k]:.6g} s: {exc}"
                    ) from None
            return into_limits(robot.model, q, q_start, t)
        except Unreachable as exc:
            first = first or exc
    raise first


def task_from_joint(task: TaskSpace, q, v, a) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact task reference of a joint reference: x(q), J v, J a + J̇ v."""
    model, data = task.robot.model, task.robot.model.createData()
    x = np.empty((len(q), task.m))
    dx, ddx = np.empty_like(x), np.empty_like(x)
    for k in range(len(q)):
        st = task.evaluate(model, data, q[k], v[k])
        x[k], dx[k], ddx[k] = st.x, st.dx, st.J @ a[k] + st.dJ_v
    return x, dx, ddx


def sample_reference(
    t: np.ndarray,
    trajectory: Trajectory,
    space: str,
    robot,
    task: TaskSpace | None = None,
    *,
    elbow: int = 1,
    q_seed=None,
    seed: int = 0,
) -> ReferenceArrays:
    """Sample ``trajectory`` (in ``space`` = "joint" or "task") at the times ``t``."""
    s = trajectory.sample_many(t)
    if space == "joint":
        if trajectory.dim != robot.nv:
            raise InvalidArgument(
                f"joint trajectory has {trajectory.dim} coordinates, the arm {robot.name!r} "
                f"has {robot.nv} joints"
            )
        q = s.value
        if robot.nq != robot.nv:  # angles → configurations (continuous joints: cos, sin)
            model, neutral = robot.model, pin.neutral(robot.model)
            q = np.array([pin.integrate(model, neutral, angles) for angles in s.value])
        if task is None:
            return ReferenceArrays(q, s.derivative, s.second_derivative)
        return ReferenceArrays(
            q,
            s.derivative,
            s.second_derivative,
            *task_from_joint(task, q, s.derivative, s.second_derivative),
        )
    if space != "task":
        raise InvalidArgument(f"unknown reference space {space!r}; valid: joint, task")
    if task is None:
        task = TaskSpace(robot)
    if trajectory.dim != task.m:
        raise InvalidArgument(
            f"task trajectory has {trajectory.dim} coordinates, the task space {task.kind!r} "
            f"has {task.m}"
        )
    q, v, a = joint_from_task(
        task, t, s.value, s.derivative, s.second_derivative, elbow=elbow, q_seed=q_seed, seed=seed
    )
    return ReferenceArrays(q, v, a, s.value, s.derivative, s.second_derivative)
