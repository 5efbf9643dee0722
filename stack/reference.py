"""A run's reference: one step's sample (:class:`Reference`, what a controller reads) and the
whole run's, sampled up front at every control time (:class:`ReferenceArrays`).

A joint trajectory gives q, v, a; where a task space is used, x = x(q_d), ẋ = J v_d and
ẍ = J a_d + J̇ v_d follow exactly. A task trajectory gives x, ẋ, ẍ; the joint part comes from
inverse kinematics at every sample (analytic 2R IK with a fixed elbow for the planar 2-link
arms, damped least squares continued from the previous sample otherwise), with
v_d = J⁺ẋ_d and a_d = J⁺(ẍ_d − J̇ v_d). An unreachable sample raises Unreachable naming its time.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from stack.errors import InvalidArgument, NotConverged, Unreachable
from stack.kinematics import TwoLinkGeometry, ik_dls, reach
from stack.task_space import TaskSpace, damped_pinv
from stack.trajectories import Trajectory

SPACES = ("joint", "task")  # the two parts of a reference, and the spaces laws work in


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
    if geometry is not None:
        try:
            q = geometry.ik_many(x, elbow)
        except Unreachable as exc:
            raise Unreachable(
                f"task reference unreachable at t = {t[exc.index]:.6g} s: {exc}"
            ) from None
    else:
        q = np.empty((n, robot.nq))
        q_prev = robot.home if q_seed is None else robot.check_q(q_seed, "q_seed")
        tol = 1e-11 * reach(task)[1]  # [m]: relative to the arm's size
        for k in range(n):
            try:
                q_prev = q[k] = ik_dls(
                    task, x[k], q_prev, tol=tol, restarts=2 if k == 0 else 0, seed=seed
                )
            except (Unreachable, NotConverged) as exc:
                raise Unreachable(
                    f"task reference unreachable at t = {t[k]:.6g} s: {exc}"
                ) from None
    zero = np.zeros(robot.nv)
    J = np.stack([task.evaluate(model, data, q[k], zero).J for k in range(n)])
    J_pinv = damped_pinv(J)
    v = np.einsum("kij,kj->ki", J_pinv, dx)
    drift = np.stack([task.evaluate(model, data, q[k], v[k]).dJ_v for k in range(n)])
    a = np.einsum("kij,kj->ki", J_pinv, ddx - drift)
    if geometry is not None:  # keep the angles continuous along the run (no 2π jumps)
        q = np.unwrap(q, axis=0)
    return q, v, a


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
