"""Inverse kinematics: the analytic 2R solution and damped-least-squares for any arm."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from stack._checks import as_vector
from stack.errors import InvalidArgument, NotConverged, Unreachable
from stack.task_space import TaskSpace


def ik_2r(x: float, y: float, a1: float, a2: float, elbow: int = 1) -> np.ndarray:
    """Joint angles (θ1, θ2) [rad] placing a 2R arm's tip at (x, y) [m].

    ``elbow = +1`` takes sin θ2 ≥ 0 (the report's IK2R), ``-1`` the other solution. Raises
    Unreachable outside the annulus |a1 − a2| ≤ r ≤ a1 + a2.
    """
    if elbow not in (1, -1):
        raise InvalidArgument(f"elbow must be +1 or -1, got {elbow!r}")
    r2 = x * x + y * y
    c2 = (r2 - a1 * a1 - a2 * a2) / (2 * a1 * a2)
    if not -1.0 - 1e-12 <= c2 <= 1.0 + 1e-12:
        raise Unreachable(
            f"target ({x:.6g}, {y:.6g}) m is at radius {np.sqrt(r2):.6g} m; reachable radii: "
            f"{abs(a1 - a2):.6g} m to {a1 + a2:.6g} m"
        )
    c2 = min(1.0, max(-1.0, c2))
    s2 = elbow * np.sqrt(1.0 - c2 * c2)
    return np.array([np.arctan2(y, x) - np.arctan2(a2 * s2, a1 + a2 * c2), np.arctan2(s2, c2)])


class TwoLinkGeometry(NamedTuple):
    """A planar 2R arm read off its model: link lengths [m] and zero-angle offsets [rad]."""

    a1: float
    a2: float
    offset1: float
    offset2: float
    base: np.ndarray  # joint 1's position in task coordinates [m]

    @classmethod
    def from_task(cls, task: TaskSpace) -> TwoLinkGeometry:
        model = task.robot.model
        if task.kind != "planar" or model.nv != 2 or model.nq != 2 or model.njoints != 3:
            raise InvalidArgument(
                f"analytic 2R IK needs a planar arm with 2 revolute joints (with limits); "
                f"{task.robot.name!r} has nq = {model.nq}, nv = {model.nv} and task kind "
                f"{task.kind!r}: use ik_dls"
            )
        data = model.createData()
        q0 = pin.neutral(model)
        pin.forwardKinematics(model, data, q0)
        p1 = task.S @ data.oMi[1].translation
        p2 = task.S @ data.oMi[2].translation
        tip = task.S @ pin.updateFramePlacement(model, data, task.frame_id).translation
        d1, d2 = p2 - p1, tip - p2
        off1 = np.arctan2(d1[1], d1[0])
        return cls(
            float(np.linalg.norm(d1)),
            float(np.linalg.norm(d2)),
            float(off1),
            float(np.arctan2(d2[1], d2[0]) - off1),
            p1,
        )

    def ik(self, x, elbow: int = 1) -> np.ndarray:
        x = as_vector("x", x, 2) - self.base
        th = ik_2r(x[0], x[1], self.a1, self.a2, elbow)
        return np.array([th[0] - self.offset1, th[1] - self.offset2])

    def ik_many(self, x: np.ndarray, elbow: int = 1) -> np.ndarray:
        """:meth:`ik` of every row of ``x`` (K, 2) [m] at once → (K, 2) [rad].

        Raises :class:`Unreachable` for the first unreachable row; its ``index`` says which.
        """
        if elbow not in (1, -1):
            raise InvalidArgument(f"elbow must be +1 or -1, got {elbow!r}")
        d = np.asarray(x, dtype=float) - self.base
        a1, a2 = self.a1, self.a2
        r2 = d[:, 0] ** 2 + d[:, 1] ** 2
        c2 = (r2 - a1 * a1 - a2 * a2) / (2 * a1 * a2)
        bad = ~((-1.0 - 1e-12 <= c2) & (c2 <= 1.0 + 1e-12))
        if bad.any():
            k = int(np.argmax(bad))
            error = Unreachable(
                f"target ({x[k][0]:.6g}, {x[k][1]:.6g}) m is at radius {np.sqrt(r2[k]):.6g} m; "
                f"reachable radii: {abs(a1 - a2):.6g} m to {a1 + a2:.6g} m"
            )
            error.index = k
            raise error
        c2 = np.clip(c2, -1.0, 1.0)
        s2 = elbow * np.sqrt(1.0 - c2 * c2)
        th1 = np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(a2 * s2, a1 + a2 * c2)
        return np.column_stack((th1 - self.offset1, np.arctan2(s2, c2) - self.offset2))


def reach(task: TaskSpace) -> tuple[np.ndarray, float]:
    """(the first moving joint's position in task coordinates [m], the arm's reach [m]).

    The reach is the length of the chain from that joint to the tracked frame: the sum of the
    distances between consecutive joint origins and from the last one to the frame, at the
    neutral configuration (the farthest any configuration can put the frame from that joint).
    """
    robot = task.robot
    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    frame = pin.updateFramePlacement(model, data, task.frame_id)
    chain, joint = [], model.frames[task.frame_id].parentJoint
    while joint > 0:
        chain.append(joint)
        joint = model.parents[joint]
    points = [data.oMi[j].translation for j in reversed(chain)] + [frame.translation]
    length = float(sum(np.linalg.norm(b - a) for a, b in zip(points, points[1:])))
    base = task.S @ points[0] if task.kind != "pose" else points[0]
    return base, max(length, 1e-9)


def ik_dls(
    task: TaskSpace,
    x_target,
    q0=None,
    *,
    tol: float = 1e-10,
    max_iter: int = 200,
    damping: float = 1e-6,
    restarts: int = 8,
    seed: int = 0,
) -> np.ndarray:
    """Configuration placing the task coordinates at ``x_target`` by damped least squares.

    Levenberg-Marquardt: q ← q ⊕ Jᵀ(JJᵀ + λ²I)⁻¹(x_target − x(q)), λ² starting at ``damping``
    [m²], shrunk after a step that lowers the error and grown after one that does not; steps are
    capped at 0.5 rad. Starts from ``q0`` (default: the robot's home), then from up to
    ``restarts`` seeded random configurations within the joint limits, until
    |x_target − x(q)| < ``tol`` [m]. Raises NotConverged with the best residual otherwise (an
    unreachable target ends here). Joints without limits (continuous, nq ≠ nv) restart from
    angles in [−π, π) about the neutral configuration.
    """
    robot = task.robot
    x_target = task.check_x(x_target, "x_target")
    q = robot.home.copy() if q0 is None else robot.check_q(q0, "q0")
    model, data = robot.model, robot.model.createData()
    zero = np.zeros(robot.nv)
    eye = np.eye(task.m)
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -np.pi)
    hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, np.pi)
    best = np.inf

    def residual(q):
        st = task.evaluate(model, data, q, zero)
        return task.error(x_target, st.x), st.J

    for attempt in range(restarts + 1):
        if attempt and robot.nq == robot.nv:
            q = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi))
        elif attempt:
            q = pin.integrate(model, pin.neutral(model), rng.uniform(-np.pi, np.pi, robot.nv))
        e, J = residual(q)
        err, lam2 = float(np.linalg.norm(e)), damping
        for _ in range(max_iter):
            if err < tol:
                return q
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * eye, e)
            norm = np.linalg.norm(dq)
            if norm > 0.5:
                dq *= 0.5 / norm
            q_new = pin.integrate(model, q, dq)
            e_new, J_new = residual(q_new)
            err_new = float(np.linalg.norm(e_new))
            if err_new < err:
                q, e, J, err, lam2 = q_new, e_new, J_new, err_new, max(lam2 * 0.1, damping)
            else:
                lam2 *= 10.0
                if lam2 > 1e6:
                    break
        if err < tol:
            return q
        best = min(best, err)
    raise NotConverged(
        f"numerical IK did not reach {x_target.tolist()} m from {restarts + 1} starts "
        f"(best residual {best:.3g} m > tol {tol:g} m): the target may be outside the workspace"
    )
