"""The mpc law's limit filter: its command made to keep the limits at the control rate.

The plan's knots are ``knot_dt`` apart (10 ms), the control period is shorter (1–2 ms), and
one real-time iteration does not converge its constraints: so a plan that keeps the velocity
limits at its knots can still leave them between, or at the next control step. The filter is
the QP laws' one-step problem (:class:`~stack.controllers.qp._AccelerationQP`, ProxQP) about
the plan's command u: the acceleration nearest a_u = M⁻¹ (u − n(q, v)) in the inertia metric,
(a − a_u)ᵀ M (a − a_u) = (τ − u)ᵀ M⁻¹ (τ − u) (Gauss's principle of least constraint), under the
torque limits and the acceleration bounds that keep the position and velocity limits at the
next step (``acceleration_bounds``, as in ``qp-inverse-dynamics``). The inertia metric, not
the plain torque distance ‖τ − u‖²: on mpc-panda-circle's first second the torque distance
left 69 mm of error where the plan's limits and the filter's met (the heavy joints took the
cut), the inertia metric 15 mm. Where u keeps them already it is returned unchanged (the QP laws'
unconstrained-minimiser shortcut), so the filter only acts where a limit is coming within a
control period.

Backends: with the compiled kernels built (:mod:`stack.controllers.kernels`), the filter
runs the same QP in one C++ call (``kernels/qp_laws.cpp``, ``Law.filter``; the tests hold it
to this body to 1e-10; with collision rows, the rows too), unless the mpc law was made with
``backend="python"`` (:func:`~stack.controllers.registry.make_controller`
sets ``kernel`` to None then). ``kernel`` says which runs.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.controllers.qp import _AccelerationQP
from stack.model._pin import mass_matrix


class LimitFilter(_AccelerationQP):
    """The torque nearest a command in the inertia metric under the one-step limits (see the
    module docstring)."""

    name = "mpc-filter"

    def __init__(self, robot, limits=None, collision=None):
        super().__init__(robot, limits, collision)
        from stack.controllers import kernels

        if kernels.why_not(self, LimitFilter) is None:
            self.kernel = kernels.build(self, LimitFilter)

    def filter(self, t: float, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The filtered torque [N·m] for the command ``u`` [N·m] at the state (q, v)."""
        if self.kernel is not None:
            return self.kernel.filter(t, q, v, u)
        model, data = self.model, self.data
        M = mass_matrix(model, data, q)
        n = pin.nonLinearEffects(model, data, q, v)
        a = np.linalg.solve(M, u - n)
        return self._torque(t, q, v, M, -M @ a, M, n, a)

    def compute(self, t, q, v, ref):  # (not a law of its own)
        raise NotImplementedError("LimitFilter filters the mpc law's command: call filter()")
