"""Linear stability of the closed loop, beside the simulation.

Method
------
The closed loop is written as a continuous-time system ż = f(t, z) with

- torque controllers: z = (q, v) and, for a controller with an integral state (``pid-gravity``,
  ``task-pid-gravity``), z = (q, v, ξ) with ξ = ∫e dt:
  q̇ = v,  v̇ = ABA_plant(q, v, sat(u(t, q, v, ξ)) − b⊙v − c⊙sign(v_d)),  ξ̇ = e(q, v);
- velocity (kinematic) controllers: z = q (and ξ for ``kinematic-pi``): q̇ = u(t, q[, ξ]).

u is the controller's own law (so any control law works, with the model it believes
in) and the dynamics are the *plant's* (mass scale, payload, friction, spring, ripple, torque limit:
model mismatch shows in the eigenvalues). The integral is set directly in the controller with
its period set to 0 (``reset(0)``) while u is evaluated (so u uses exactly ξ), and ξ̇ is read
from the controller too: the change of its integral over one probing call of period h, divided
by h. The controller's period, integral and scalar attributes are saved before and restored
after. u is the controller's :attr:`~stack.controllers.Controller.step`, on its backend.

A = ∂f/∂z is taken by central finite differences (step ``eps`` on every coordinate, q perturbed
in the tangent space: q = q_d ⊕ δq) about the reference, z* = (q_d(t_k), v_d(t_k), ξ = 0), at
``samples`` reference times evenly spread over the run, t = 0 and the end included (the default
5: t = 0, T/4, T/2, 3T/4, T; ``samples=1``: the reference's start only). Coulomb friction is
frozen at sign(v_d) (its derivative is zero almost everywhere, undefined at v = 0); joint
position stops are ignored; a torque saturated at the reference has zero derivative.

Verdict: ``stable`` iff every eigenvalue of A at every sampled time has real part < −tol.
Frozen-time eigenvalues are exact for a constant reference (a set point: the closed loop is
then time-invariant about it); for a time-varying reference they are a heuristic (a frozen-time
stable system can be unstable when its parameters vary fast). The analysis is continuous-time:
it says nothing about instability caused by the step dt itself (e.g. kd·dt > 2 with explicit
integration), which the sweep's map then shows as a disagreement with the simulation.

Computed torque with a perfect model gives ë + Kd ė + Kp e = 0 exactly: A = [[0, I], [−Kp, −Kd]],
eigenvalues the roots of s² + Kd s + Kp, each nv times (tests/test_stability.py checks this).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

EPS = 1e-6  # finite-difference step on every state coordinate [rad, rad/s, rad·s or m·s]
TOL = 1e-6  # [1/s]: stable iff max Re λ < −TOL
SAMPLES = 5
_PROBE = 1e-6  # [s]: period of the call that reads ξ̇ from the controller


@dataclass
class Linearisation:
    """The Jacobians A at the sampled reference times and the verdict."""

    times: np.ndarray
    jacobians: list = field(default_factory=list)
    eigenvalues: list = field(default_factory=list)
    state: tuple = ()  # names of z's blocks, e.g. ("q", "v", "integral")
    tol: float = TOL

    @property
    def max_real(self) -> float:
        """max Re λ over every sampled time [1/s] (NaN when an A is not finite)."""
        values = [np.max(ev.real) if np.all(np.isfinite(ev)) else np.nan for ev in self.eigenvalues]
        return float(np.max(values)) if values else float("nan")

    @property
    def stable(self) -> bool:
        m = self.max_real
        return bool(np.isfinite(m) and m < -self.tol)


def _integral_get(controller):
    state = controller.state
    return None if "integral" not in state else np.array(state["integral"], dtype=float)


def _integral_set(controller, value: np.ndarray) -> None:
    controller.integral.value = value  # in place: a compiled kernel shares the array


def _snapshot(controller) -> dict:
    """What probing changes: the period, the integral and the law's scalar attributes."""
    scalars = {k: v for k, v in vars(controller).items()
               if isinstance(v, (int, float)) and k != "_dt"}  # (the period: by reset)
    if hasattr(controller, "last_lyapunov"):  # a property: a compiled kernel keeps it
        scalars["last_lyapunov"] = controller.last_lyapunov
    return {"dt": controller.dt, "scalars": scalars, "integral": _integral_get(controller)}


def _restore(controller, snap: dict) -> None:
    controller.reset(snap["dt"])  # the period reaches a kernel through reset only
    for k, v in snap["scalars"].items():
        setattr(controller, k, v)
    if snap["integral"] is not None:
        _integral_set(controller, snap["integral"])


class ClosedLoop:
    """f(k, z) of a built :class:`~stack.scenario.Setup` (see the module docstring)."""

    def __init__(self, setup):
        self.setup = setup
        self.controller = setup.controller
        self.plant = setup.plant
        self.robot = setup.robot
        self.kinematic = self.controller.command == "velocity"
        self.n_int = 0
        integral = _integral_get(self.controller)
        if integral is not None:
            self.n_int = integral.shape[0]
        nv = self.robot.nv
        self.blocks = (("q",) if self.kinematic else ("q", "v")) + (
            ("integral",) if self.n_int else ()
        )
        self.size = (nv if self.kinematic else 2 * nv) + self.n_int

    def f(self, k: int, dz: np.ndarray) -> np.ndarray:
        """ż at the reference sample k perturbed by dz (tangent coordinates)."""
        ref = self.setup.reference.at(k)
        t = float(self.setup.t[k])
        nv = self.robot.nv
        model = self.robot.model
        q = pin.integrate(model, ref.q, dz[:nv])
        if self.kinematic:
            v = np.zeros(nv)
            rest = dz[nv:]
        else:
            v = ref.v + dz[nv : 2 * nv]
            rest = dz[2 * nv :]
        ctrl = self.controller
        xi_dot = np.zeros(0)
        if self.n_int:  # (reset clears the integral: it is set after each)
            xi = rest[: self.n_int].copy()
            ctrl.reset(_PROBE)
            _integral_set(ctrl, xi)
            ctrl.step(t, q, v, ref)
            xi_dot = (_integral_get(ctrl) - xi) / _PROBE
        ctrl.reset(0.0)  # period 0: u uses exactly ξ
        if self.n_int:
            _integral_set(ctrl, xi)
        u = np.asarray(ctrl.step(t, q, v, ref), dtype=float)
        if self.kinematic:
            return np.concatenate([u, xi_dot])
        plant = self.plant
        tau = plant.saturate(u)
        fr = plant.friction
        tau = tau - fr.b * v - fr.c * np.sign(ref.v) + plant.effects.torque(q)
        a = pin.aba(plant.model, plant.data, q, v, tau)
        return np.concatenate([v, a, xi_dot])

    def jacobian(self, k: int, eps: float = EPS) -> np.ndarray:
        """A = ∂f/∂z at the reference sample k by central differences (controller restored)."""
        snap = _snapshot(self.controller)
        try:
            A = np.empty((self.size, self.size))
            dz = np.zeros(self.size)
            for j in range(self.size):
                dz[j] = eps
                f_plus = self.f(k, dz)
                dz[j] = -eps
                f_minus = self.f(k, dz)
                dz[j] = 0.0
                A[:, j] = (f_plus - f_minus) / (2 * eps)
        finally:
            _restore(self.controller, snap)
        return A


def sample_indices(n: int, samples: int) -> np.ndarray:
    """``samples`` reference indices evenly spread over 0..n−1 (0 and n−1 included)."""
    if samples <= 1 or n <= 1:
        return np.array([0])
    return np.unique(np.round(np.linspace(0, n - 1, samples)).astype(int))


def linearise(setup, *, samples: int = SAMPLES, eps: float = EPS, tol: float = TOL):
    """The :class:`Linearisation` of a built scenario (``stack.scenario.build`` or ``run``)."""
    loop = ClosedLoop(setup)
    idx = sample_indices(len(setup.t), samples)
    out = Linearisation(times=np.asarray(setup.t)[idx], state=loop.blocks, tol=tol)
    with np.errstate(all="ignore"):
        for k in idx:
            A = loop.jacobian(int(k), eps)
            out.jacobians.append(A)
            if np.all(np.isfinite(A)):
                out.eigenvalues.append(np.linalg.eigvals(A))
            else:
                out.eigenvalues.append(np.full(loop.size, np.nan, dtype=complex))
    return out
