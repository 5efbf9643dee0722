"""Joint axes in the world frame, and the common axis of a planar arm.

An arm is planar when all its revolute axes are parallel: every link then moves in planes
normal to that one axis. Used for the default task kind (:mod:`stack.model.robot`), the task plane
(:func:`stack.task_space.plane_axes`) and the gravity check (:mod:`stack.model.check`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

PARALLEL_TOL = 1e-9  # two unit axes a, b are parallel (or opposite) when |a × b| < this


def revolute_axes_world(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """World direction of each revolute degree of freedom's axis at ``q``, shape (k, 3).

    Read from the angular rows of the world-frame joint Jacobian (a revolute column's angular
    part is its unit axis); prismatic columns, with zero angular part, are left out.
    """
    J = pin.computeJointJacobians(model, model.createData(), q).reshape(6, model.nv)  # nv = 1: 1-D
    angular = J[3:, :].T
    return angular[np.linalg.norm(angular, axis=1) > 0.5]


def planar_axis(
    model: pin.Model, *, min_revolute: int = 1, revolute_only: bool = False
) -> np.ndarray | None:
    """The unit axis (3,) shared by every revolute joint of ``model``, or None.

    Axes are taken at the neutral configuration and compared with :data:`PARALLEL_TOL`; the
    axis returned points along the first revolute joint's. None when two revolute axes are not
    parallel, when there are fewer than ``min_revolute`` (≥ 1) revolute degrees of freedom, or,
    with ``revolute_only``, when some degree of freedom is not revolute (a prismatic joint);
    otherwise prismatic joints are ignored.
    """
    axes = revolute_axes_world(model, pin.neutral(model))
    if len(axes) < max(min_revolute, 1) or (revolute_only and len(axes) != model.nv):
        return None
    if np.any(np.linalg.norm(np.cross(axes, axes[0]), axis=1) >= PARALLEL_TOL):
        return None
    return axes[0] / np.linalg.norm(axes[0])
