"""Learning-based computed torque (Nguyen-Tuong, Seeger and Peters, ACC 2008).

    a* = a_d + Kd ė + Kp e,    τ = M(q) a* + n(q, v) + r̂(x) = rnea(q, v, a*) + r̂(x)

with e = q_d − q, ė = v_d − v, and r̂ the residual torque learned from the arm's earlier runs
(``scripts/learn.py``: r = τ − τ_model(q, v, a), a Gaussian process per joint,
:mod:`stack.learning`). Where r̂ is evaluated (``residual_at``):

``reference`` (default)  x = (q_d, v_d, a_d): a feed-forward. The reference is smooth and
                         free of sensor noise, so no measurement noise goes through the GP
                         into the torque; r̂ does not depend on the state, so the loop's
                         stability is computed torque's (the GP's slope is not in the
                         feedback); and once the arm tracks, the reference is where the
                         training data lie. Its cost: while the arm is far from the path
                         (a start off it), r̂ is the torque of where the arm should be.
``measured``             x = (q, v, a*): the learned inverse dynamics at the measured state
                         and the commanded acceleration (the paper's form), a feedback:
                         right where the arm is, but it feeds q and v's noise through r̂.

σ̂ of each prediction (the GP's standard deviation of a measured residual [N·m]) is logged
with r̂ for every step (``residual_sigma`` and ``residual_hat`` in log.npz): a step computes
r̂ alone and keeps its input x, and σ̂ of those inputs is computed once the run is over
(:meth:`LearnedComputedTorque.diagnostics`, the same numbers, off the control path). Without a
``residual`` (None) r̂ = 0: the law is computed torque (what generic tests build); a run
(:func:`stack.scenario.build`) refuses it without one.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.controllers.base import Controller
from stack.errors import InvalidArgument
from stack.model.robot import Robot
from stack.reference import Reference

__all__ = ["RESIDUAL_AT", "LearnedComputedTorque", "residual_options"]

RESIDUAL_AT = ("reference", "measured")


class LearnedComputedTorque(Controller):
    """τ = rnea(q, v, a_d + Kd ė + Kp e) + r̂ (see the module docstring)."""

    name = "learned-computed-torque"
    gain_names = ("kp", "kd")
    gain_units = {"kp": "1/s²", "kd": "1/s"}
    diagnostics_name = "residual"  # summary.json's key for diagnostics_summary()

    def __init__(self, robot: Robot, kp=4.0, kd=4.0, residual=None, residual_at="reference"):
        super().__init__(robot)
        self.set_gains(kp=kp, kd=kd)
        if residual_at not in RESIDUAL_AT:
            raise InvalidArgument(f"--residual-at {residual_at!r}: give "
                                  f"{' or '.join(RESIDUAL_AT)}")
        self.residual_at = residual_at
        self.residual_source = None
        if residual is None:
            self.residual = None
        elif hasattr(residual, "predict_one"):  # a ResidualModel already loaded
            self.residual = residual
        else:
            from stack.learning.residual import load_residual

            self.residual_source = str(residual)
            self.residual = load_residual(residual)
        if self.residual is not None:
            self.residual.check_arm(robot, f"--residual {self.residual_source or '(model)'!r}")
        self._r_hat: list[np.ndarray] = []
        self._inputs: list[np.ndarray] = []
        self._sigma: np.ndarray | None = None  # σ̂ of the inputs, computed after the run

    def __repr__(self) -> str:
        return (f"LearnedComputedTorque(residual={self.residual_source!r}, "
                f"at={self.residual_at!r}, M={getattr(self.residual, 'size', 0)})")

    def reset(self, dt: float) -> None:
        super().reset(dt)
        self._r_hat, self._inputs, self._sigma = [], [], None

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        model = self.model
        a = ref.a + self._kd(ref.v - v) + self._kp(pin.difference(model, q, ref.q))
        tau = pin.rnea(model, self.data, q, v, a)
        if self.residual is None:
            return tau
        x = np.concatenate((ref.q, ref.v, ref.a) if self.residual_at == "reference"
                           else (q, v, a))
        r_hat = self.residual.mean_one(x)
        self._r_hat.append(r_hat)
        self._inputs.append(x)
        return tau + r_hat

    def diagnostics(self) -> dict[str, np.ndarray]:
        """r̂ and σ̂ [N·m] of each control step (one row per step), for log.npz."""
        nv = self.robot.nv
        r_hat = np.array(self._r_hat).reshape(-1, nv)
        if not len(r_hat):
            return {"residual_hat": r_hat, "residual_sigma": r_hat.copy()}
        if self._sigma is None or len(self._sigma) != len(r_hat):  # (once per run)
            self._sigma = self.residual.predict(np.array(self._inputs))[1]
        return {"residual_hat": r_hat, "residual_sigma": self._sigma}

    def diagnostics_summary(self) -> dict:
        d = self.diagnostics()
        s, r = d["residual_sigma"], d["residual_hat"]
        return {"file": self.residual_source, "at": self.residual_at,
                "inducing": getattr(self.residual, "size", 0),
                "sigma_mean": s.mean(axis=0).tolist() if len(s) else None,
                "sigma_max": s.max(axis=0).tolist() if len(s) else None,
                "residual_rms": np.sqrt(np.mean(r**2, axis=0)).tolist() if len(r) else None}


def residual_options(scenario, cls, controller: str) -> dict:
    """The learned law's constructor options from a Scenario (``residual``, ``residual_at``);
    {} for another law, which given either is an error naming them. The learned law without
    a residual folder is an error too (one line: how to make one)."""
    given = [flag for name, flag in (("residual", "--residual"), ("residual_at", "--residual-at"))
             if getattr(scenario, name, None) is not None]
    if not issubclass(cls, LearnedComputedTorque):
        if given:
            raise InvalidArgument(f"{', '.join(given)}: options of learned-computed-torque, "
                                  f"which controller {controller!r} is not")
        return {}
    if scenario.residual is None:
        raise InvalidArgument(f"controller {controller!r} needs --residual DIR: the --out "
                              "folder of scripts/learn.py --log RUN... (see docs/learning.md)")
    return {"residual": scenario.residual, "residual_at": scenario.residual_at}
