"""What is tracked: the end-effector coordinates x(q), their Jacobian J (m × nv) and drift J̇·v.

Kinds
-----
``planar``   m = 2: the two in-plane coordinates of a planar arm, in the report's (X, Y). The
             plane is normal to the common joint axis a; X is the world axis most normal to a
             (world x for the shipped arms) and Y = a × X, so a positive joint angle turns X
             towards Y (θ = 0 horizontal, positive θ1 raises the arm).
``position`` m = 3: the frame's world position.
``pose``     m = 6: world position and orientation, x = [p, r] with r = log₃(R) the rotation
             vector [rad]; velocities are [ṗ, ω] (ω the world angular velocity) and the error
             is [p_d − p, log₃(R_d Rᵀ)] (:meth:`TaskSpace.error`), so orientation errors are
             measured on SO(3), not by subtracting rotation vectors.

Everything comes from Pinocchio frame quantities in the LOCAL_WORLD_ALIGNED convention: the
linear rows of the frame Jacobian and the frame's classical acceleration at a = 0, which is
exactly J̇·v for the tracked point.

Damping near singularities
--------------------------
:func:`damped_inverse_spd` inverts J M⁻¹ Jᵀ (for Λ) and J Jᵀ (for J⁺) in their eigenbasis and
adds λ² only along directions whose eigenvalue w falls below ``rcond · w_max``, with
λ² = (1 − (w/threshold)²) · threshold: exact away from singularities, bounded (≤ 1/threshold)
at them, continuous in between.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from stack._checks import as_vector
from stack.errors import InvalidArgument
from stack.model.joint_axes import planar_axis
from stack.model.robot import Robot

KINDS = ("planar", "position", "pose")
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
RCOND = 1e-3  # damping threshold relative to the largest eigenvalue


class TaskState(NamedTuple):
    """Task quantities at one state: x [m], dx = J·v [m/s], J (m × nv), dJ_v = J̇·v [m/s²]."""

    x: np.ndarray
    dx: np.ndarray
    J: np.ndarray
    dJ_v: np.ndarray


def damped_inverse_spd(A: np.ndarray, rcond: float = RCOND) -> np.ndarray:
    """Inverse of a symmetric positive semi-definite matrix, damped along near-null directions.

    ``A`` may be a stack (..., n, n): each matrix is inverted on its own.
    """
    w, V = np.linalg.eigh(A)
    threshold = rcond * np.maximum(w[..., -1:], np.finfo(float).tiny)
    low = w < threshold
    if low.any():
        w = w + np.where(low, (1.0 - (np.maximum(w, 0.0) / threshold) ** 2) * threshold, 0.0)
    return (V / w[..., None, :]) @ np.swapaxes(V, -1, -2)


def damped_pinv(J: np.ndarray, rcond: float = RCOND) -> np.ndarray:
    """Right pseudo-inverse Jᵀ(JJᵀ)⁻¹ of a task Jacobian (or a stack of them, (..., m, nv)),
    damped like :func:`damped_inverse_spd`."""
    Jt = np.swapaxes(J, -1, -2)
    return Jt @ damped_inverse_spd(J @ Jt, rcond)


def plane_axes(robot: Robot) -> np.ndarray:
    """The (2, 3) world directions (X, Y) of a planar arm's plane; see the module docstring."""
    a = planar_axis(robot.model)
    if a is None:
        raise InvalidArgument(
            f"robot {robot.name!r} is not planar (its joint axes are not all parallel); "
            "use task kind 'position'"
        )
    world = np.eye(3)
    ex = world[np.argmin(np.abs(world @ a))]
    ex = ex - (ex @ a) * a
    ex /= np.linalg.norm(ex)
    S = np.array([ex, np.cross(a, ex)])
    S[np.abs(S) < 1e-12] = 0.0  # exact zeros for axis-aligned planes
    return S


class TaskSpace:
    """The tracked coordinates of one frame.

    Parameters
    ----------
    robot : the arm.
    kind : ``"planar"`` or ``"position"``; default: the robot's ``task_kind``.
    frame : the tracked frame; default: the robot's end effector.
    """

    def __init__(self, robot: Robot, kind: str | None = None, frame: str | None = None):
        kind = kind or robot.task_kind
        if kind not in KINDS:
            raise InvalidArgument(f"unknown task kind {kind!r}; valid kinds: {', '.join(KINDS)}")
        self.robot = robot
        self.kind = kind
        self.frame = frame or robot.ee_frame
        self.frame_id = robot.frame_id(self.frame)
        self.S = plane_axes(robot) if kind == "planar" else np.eye(3)  # rows: world directions
        self.m = 6 if kind == "pose" else self.S.shape[0]
        # e = x_d ⊖ x: a plain difference but for orientations
        self.error = self._pose_error if kind == "pose" else np.subtract
        self._zero_v = np.zeros(robot.nv)
        # rows of world axes (every shipped plane, and 3-D position) are picked by indexing
        axis_rows = np.all(np.isin(self.S, (0.0, 1.0)), axis=1) & (self.S.sum(axis=1) == 1)
        self._rows = np.argmax(self.S, axis=1) if axis_rows.all() else None

    def __repr__(self) -> str:
        return f"TaskSpace({self.kind!r}, frame={self.frame!r}, m={self.m})"

    # --------------------------------------------------------------- hot path (no checks)
    def evaluate(self, model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray) -> TaskState:
        """x, J·v, J and J̇·v at (q, v) with one kinematics pass on ``data``."""
        pin.forwardKinematics(model, data, q, v, self._zero_v)
        J6 = pin.computeFrameJacobian(model, data, q, self.frame_id, LWA)
        oMf = pin.updateFramePlacement(model, data, self.frame_id)
        if self.kind == "pose":
            acc6 = pin.getFrameClassicalAcceleration(model, data, self.frame_id, LWA).vector
            x = np.concatenate((oMf.translation, pin.log3(oMf.rotation)))
            return TaskState(x, J6 @ v, J6, acc6)
        acc = pin.getFrameClassicalAcceleration(model, data, self.frame_id, LWA).linear
        rows = self._rows
        if rows is not None:
            J = J6[rows]
            return TaskState(oMf.translation[rows], J @ v, J, acc[rows])
        S = self.S
        J = S @ J6[:3]
        return TaskState(S @ oMf.translation, J @ v, J, S @ acc)

    def position_of(self, model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(model, data, q)
        oMf = pin.updateFramePlacement(model, data, self.frame_id)
        if self.kind == "pose":
            return np.concatenate((oMf.translation, pin.log3(oMf.rotation)))
        translation = oMf.translation
        return translation[self._rows] if self._rows is not None else self.S @ translation

    def jacobian_time_variation(self, model: pin.Model, data: pin.Data) -> np.ndarray:
        """J̇ (m × nv) of the task, after ``pin.computeJointJacobiansTimeVariation`` on ``data``."""
        dJ6 = pin.getFrameJacobianTimeVariation(model, data, self.frame_id, LWA)
        if self.kind == "pose":
            return dJ6
        return dJ6[self._rows] if self._rows is not None else self.S @ dJ6[:3]

    @staticmethod
    def _pose_error(x_ref: np.ndarray, x: np.ndarray) -> np.ndarray:
        """[p_d − p, log₃(R_d Rᵀ)] for poses x = [p, r] [m, rad]."""
        R_err = pin.exp3(x_ref[3:]) @ pin.exp3(x[3:]).T
        return np.concatenate((x_ref[:3] - x[:3], pin.log3(R_err)))

    def world_points(self, x: np.ndarray) -> np.ndarray:
        """(K, m) task positions → (K, 3) world points [m] (the position part of a pose)."""
        return x[:, : self.S.shape[0]] @ self.S

    # --------------------------------------------------------------- user-facing
    def x(self, q) -> np.ndarray:
        """Task position x(q) [m]."""
        return self.position_of(self.robot.model, self.robot.data, self.robot.check_q(q))

    def jacobian(self, q) -> np.ndarray:
        """Task Jacobian J(q), shape (m, nv) [m/rad]."""
        return self.state(q, self._zero_v).J

    def dJ_v(self, q, v) -> np.ndarray:
        """Drift J̇(q, v)·v [m/s²]."""
        return self.state(q, v).dJ_v

    def state(self, q, v) -> TaskState:
        robot = self.robot
        return self.evaluate(robot.model, robot.data, robot.check_q(q), robot.check_v(v))

    def inertia(self, q) -> np.ndarray:
        """Task-space inertia Λ = (J M⁻¹ Jᵀ)⁻¹ [kg], damped near singularities."""
        M = self.robot.mass_matrix(q)
        J = self.jacobian(q)
        return damped_inverse_spd(J @ np.linalg.solve(M, J.T))

    def bias(self, q, v) -> np.ndarray:
        """Task-space bias force μ = Λ(J M⁻¹ n − J̇·v) [N], so Λẍ + μ = J̄ᵀτ."""
        q, v = self.robot.check_q(q), self.robot.check_v(v)
        M = self.robot.mass_matrix(q)
        n = self.robot.nonlinear_effects(q, v)
        st = self.state(q, v)
        Lambda = damped_inverse_spd(st.J @ np.linalg.solve(M, st.J.T))
        return Lambda @ (st.J @ np.linalg.solve(M, n) - st.dJ_v)

    def check_x(self, x, name: str = "x") -> np.ndarray:
        return as_vector(name, x, self.m)
