"""Thin wrappers over Pinocchio calls whose Python behaviour changed between versions."""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def _crba_is_full() -> bool:
    """Whether ``pin.crba`` returns the full symmetric M (Pinocchio 4) or its upper triangle."""
    model = pin.Model()
    parent = 0
    for i in range(2):
        placement = pin.SE3(np.eye(3), np.array([i, 0, 0.0]))
        parent = model.addJoint(parent, pin.JointModelRY(), placement, f"j{i}")
        model.appendBodyToJoint(parent, pin.Inertia.FromSphere(1.0, 0.1), pin.SE3.Identity())
    M = pin.crba(model, model.createData(), np.array([0.3, 0.4]))
    return bool(M[1, 0] != 0.0)


CRBA_FULL = _crba_is_full()


def mass_matrix(model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """M(q) by CRBA, always full and symmetric [kg·m²]."""
    M = pin.crba(model, data, q)
    return M if CRBA_FULL else np.triu(M) + np.triu(M, 1).T
