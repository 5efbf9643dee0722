"""Adaptive computed torque (Slotine–Li): the model's inertial parameters estimated online.

With e = q_d − q, ė = v_d − v, the reference velocity and acceleration v_r = v_d + Λ e,
a_r = a_d + Λ ė and the sliding variable s = ė + Λ e = v_r − v:

    τ = Y(q, v, v_r, a_r) θ̂ + K_D s,        θ̂̇ = Γ Yᵀ s

where θ holds every body's ten dynamic parameters (m, m·c, the inertia about the joint frame:
Pinocchio's ``Inertia.toDynamicParameters`` order) and Y θ = M(q) a_r + C(q, v) v_r + g(q).
Pinocchio's regressor Y_p(q, v, a) (``computeJointTorqueRegressor``: Y_p θ = rnea(q, v, a))
gives Y by polarisation, as the Christoffel C(q, v) v_r is the symmetric bilinear form
B(v, v_r) of c(q, v) = C(q, v) v = B(v, v):

    Y(q, v, v_r, a_r) = Y_p(q, 0, a_r) + ¼ [Y_p(q, v + v_r, 0) − Y_p(q, v − v_r, 0)]
                      = 2 Y_p(q, (v + v_r)/(2√2), a_r) − Y_p(q, (v − v_r)/2, a_r)

(the second form, two calls instead of three, is the one computed; Pinocchio's
``computeCoriolisMatrix`` is that C, to 1e-15, and Ṁ − 2C is skew-symmetric as the stability
proof needs). The compiled kernel forms neither Y nor Yᵀ: Y_p θ is the rnea backward pass of
the body wrenches B_i θ_i (B_i = ``bodyRegressor`` at body i's velocity and acceleration), and
Y_pᵀ s is B_iᵀ V_i(s) per body, V_i(s) body i's velocity under the joint velocity s (virtual
power; V_i(s) = −2 V_i((v − v_r)/2)). That is two forward passes and one backward pass where
two ``computeJointTorqueRegressor`` calls walk from every body to the root, and the same
numbers to 1e-10 (tested). With the Lyapunov function
V = ½ sᵀ M s + ½ θ̃ᵀ Γ⁻¹ θ̃, V̇ = −sᵀ K_D s ≤ 0 in continuous time; the update here is explicit
Euler over the control period, with θ̂ used, then updated.

Projection (``projection="consistent"``, the default): when an update takes the estimate
beyond a boundary layer δ of the physically consistent parameters (every body's
pseudo-inertia positive semidefinite: a mass ≥ 0 and an inertia some mass distribution has;
δ = 1e-3 of its norm, ``"consistent:DELTA"`` sets it, ``"consistent:0"`` projects after every
update), it is mapped back onto them by a projection in the metric of the Lyapunov function
below, so that it keeps V from rising (:mod:`stack.controllers.consistency`). Unprojected
(``projection="none"``) the estimate leaves that set on every run measured (E6, adaptive-pe,
UR5; on E6 within the first second: a negative mass or an inertia that breaks the triangle
inequality).

Λ [1/s] is ``--kp`` (default 10), K_D [N·m·s/rad] is ``--kd`` (default 20 1/s × each joint's
diagonal of M(q_home)). Γ (``--gamma``) is a scalar times the identity (default 1), or shaped
by the reference's excitation (``--gamma excitation[:RATE]``, :func:`excitation_gain`):

    Γ = RATE · R⁻¹,   R = mean over the reference of Yᵀ K_D⁻¹ Y at (q_d, v_d, v_d, a_d)

(directions where R's eigenvalue is below 1e-4 of its largest, which the reference barely
excites, get the gain of the most excited one, RATE/λ_max). While s is small, s ≈ K_D⁻¹ Y θ̃ and so
θ̃̇ ≈ −Γ Yᵀ K_D⁻¹ Y θ̃: R is the adaptation's rate matrix per unit Γ, and this Γ gives every
direction the reference excites the same rate, RATE [1/s] (default 0.2). With a scalar Γ the
rates spread as R's eigenvalues do: on the 2-DOF arm under gravity over a two-frequency sine
they span 3500×, the weakest (link 1's inertia beside the gravity terms) a time constant of
about an hour at Γ = 1; shaped, the base parameters converge within 60 s (tested). Any
constant symmetric positive definite Γ keeps the Lyapunov argument. The initial estimate is
the controller's (nominal) model. With the projection, V's Γ is the projection's Γ' =
Γ + g N Nᵀ (N the directions no torque depends on, :mod:`stack.controllers.consistency`):
the same law, since Nᵀ Yᵀ = 0.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stack.controllers.base import Controller
from stack.controllers.consistency import BASIS, LAYER, ROUNDS, ConsistentProjection
from stack.errors import InvalidArgument
from stack.identification.regressor import model_parameters
from stack.model._pin import mass_matrix
from stack.model.robot import Robot
from stack.reference import Reference

GAMMA = 1.0  # adaptation gain Γ (× identity) [parameter units² per (N·m·rad/s·s)]
EXCITATION_RATE = 0.2  # the rate [1/s] of every excited direction under an excitation-shaped Γ
EXCITATION_FLOOR = 1e-4  # R's eigenvalues below this share of its largest: the largest's gain
EXCITATION_SAMPLES = 2000  # reference samples R is averaged over (evenly spaced)
# the default K_D: 20 1/s times each joint's diagonal of M at home [N·m·s/rad] (a K_D in
# torque units that suits a shoulder makes a light wrist unstable at dt = 10 ms)
KD_PER_INERTIA = 20.0
_SQRT8_INV = 1.0 / np.sqrt(8.0)


def projection_layer(value) -> float | None:
    """The boundary layer δ of a projection's name (module docstring): ``"consistent"``
    gives ``LAYER``, ``"consistent:DELTA"`` DELTA (0 ≤ DELTA < 1), ``"none"`` None."""
    valid = "valid projections: consistent, consistent:DELTA (0 <= DELTA < 1), none"
    if value == "none":
        return None
    kind, _, delta = str(value).partition(":")
    if kind != "consistent" or (value != "consistent" and not delta):
        raise InvalidArgument(f"unknown projection {value!r}; {valid}")
    if not delta:
        return LAYER
    try:
        layer = float(delta)
    except ValueError:
        layer = float("nan")
    if not 0.0 <= layer < 1.0:
        raise InvalidArgument(f"projection {value!r}: the layer DELTA must be a number in "
                              f"[0, 1); {valid}")
    return layer


def parameters_of(model: pin.Model) -> np.ndarray:
    """θ: every body's ten dynamic parameters, in joint order (the identification's order,
    :func:`stack.identification.regressor.model_parameters`)."""
    return model_parameters(model)


class AdaptiveComputedTorque(Controller):
    """Slotine–Li adaptive computed torque (see the module docstring)."""

    name = "adaptive-computed-torque"
    gain_names = ("lam", "kd")
    gain_units = {"lam": "1/s", "kd": "N·m·s/rad"}
    diagnostics_name = "adaptation"  # summary.json's key for diagnostics_summary()

    def __init__(self, robot: Robot, lam=10.0, kd=None, gamma=GAMMA, projection="consistent"):
        super().__init__(robot)
        self._projection_kind, self._projection = "none", None
        self._gamma = None
        self.projection = projection
        if kd is None:  # scaled by each joint's inertia: a light wrist gets a light K_D
            kd = KD_PER_INERTIA * np.diag(mass_matrix(robot.model, self.data, robot.home))
        self.set_gains(lam=lam, kd=kd)
        self.theta_nominal = parameters_of(robot.model)
        self._theta = self.theta_nominal.copy()  # θ̂, updated in place (a kernel shares it)
        self.gamma = gamma
        self._history: list[np.ndarray] = []
        self.true_parameters: np.ndarray | None = None  # the plant's, where a run knows them

    @property
    def theta(self) -> np.ndarray:
        """θ̂, the current estimate (the array itself: a compiled kernel updates it in place)."""
        return self._theta

    @theta.setter
    def theta(self, value) -> None:
        self._theta[:] = value

    def kernel_params(self) -> dict:
        """What the compiled kernel shares besides the gains: θ̂'s array, Γ and the
        projection's metric (None: no projection) and constants."""
        return {"theta": self._theta, "gamma": self._gamma,
                "projection": self._projection_params()}

    def _projection_params(self):
        if self._projection is None:
            return None
        return {"G": self._projection.gamma_metric, "basis": BASIS,
                "stop": self._projection.stop, "rounds": ROUNDS,
                "layer": self._projection.layer}

    @property
    def projection(self) -> str:
        """What keeps θ̂ plausible after each update: ``"consistent"`` (every body's
        pseudo-inertia positive semidefinite, to the boundary layer δ = ``LAYER`` of
        :mod:`stack.controllers.consistency`), ``"consistent:DELTA"`` (to δ = DELTA; 0: on
        every step, to TOL) or ``"none"``."""
        return self._projection_kind

    @projection.setter
    def projection(self, value: str) -> None:
        layer = projection_layer(value)
        self._projection_kind = value
        self._projection = (None if layer is None
                            else ConsistentProjection(self.model, layer))
        if self._gamma is not None:
            self._gamma_changed()

    @property
    def gamma(self) -> float | np.ndarray:
        """Γ: a positive scalar (times the identity) or a symmetric positive definite matrix
        (one row per parameter)."""
        return self._gamma

    @gamma.setter
    def gamma(self, value) -> None:
        p = len(self.theta_nominal)
        G = np.asarray(value, dtype=float)
        if G.ndim == 0:
            if not (G > 0 and np.isfinite(G)):
                raise InvalidArgument(f"gamma must be a positive number, got {value}")
            self._gamma = float(G)
            self._gamma_changed()
            return
        if G.shape != (p, p) or not np.all(np.isfinite(G)) or not np.allclose(G, G.T):
            raise InvalidArgument(f"gamma must be a number or a symmetric {p}x{p} matrix "
                                  f"(one row per parameter), got shape {G.shape}")
        w = np.linalg.eigvalsh(G)
        if w[0] <= 0:
            raise InvalidArgument(f"gamma must be positive definite (smallest eigenvalue "
                                  f"{w[0]:.3g})")
        self._gamma = G.copy()
        self._gamma_changed()

    def _gamma_changed(self) -> None:
        """V's Γ⁻¹ (the projection's metric, with one) and the kernel's copies."""
        if self._projection is None:
            G = self._gamma
            self._gamma_inv = 1.0 / G if np.ndim(G) == 0 else np.linalg.inv(G)
        else:
            self._projection.set_gamma(self._gamma)
            self._gamma_inv = np.linalg.inv(self._projection.gamma_metric)
        if self.kernel is not None:
            self.kernel.set_gamma(self._gamma)
            self.kernel.set_projection(self._projection_params())

    def lyapunov_weight(self, theta_error: np.ndarray) -> float:
        """θ̃ᵀ Γ⁻¹ θ̃ (twice the parameter part of V; Γ' with the projection)."""
        g = self._gamma_inv
        return float(theta_error @ (g * theta_error if np.ndim(g) == 0 else g @ theta_error))

    def reset(self, dt: float) -> None:
        super().reset(dt)
        self._theta[:] = self.theta_nominal
        self._history = []
        if self._projection is not None:
            self._projection.reset()
        if self.kernel is not None:
            self.kernel.clear_history()

    def regressor(self, q, v, v_r, a_r) -> np.ndarray:
        """Y(q, v, v_r, a_r): Y θ = M(q) a_r + C(q, v) v_r + g(q), from two regressor calls:
        Y = 2 Y_p(q, (v + v_r)/(2√2), a_r) − Y_p(q, (v − v_r)/2, a_r). With c(x) = B(x, x)
        the bilinear Coriolis form, 2 c((v + v_r)/(2√2)) − c((v − v_r)/2) = B(v, v_r), and
        the acceleration and gravity parts add up to one each (2 − 1)."""
        model, data = self.model, self.data
        Y = 2.0 * pin.computeJointTorqueRegressor(model, data, q, (v + v_r) * _SQRT8_INV, a_r)
        return Y - pin.computeJointTorqueRegressor(model, data, q, 0.5 * (v - v_r), a_r)

    def compute(self, t, q, v, ref: Reference) -> np.ndarray:
        e = pin.difference(self.model, q, ref.q)
        de = ref.v - v
        v_r = ref.v + self._lam(e)
        a_r = ref.a + self._lam(de)
        s = de + self._lam(e)
        Y = self.regressor(q, v, v_r, a_r)
        tau = Y @ self._theta + self._kd(s)
        step = Y.T @ s
        gamma = self._gamma
        theta = self._theta + self.dt * (gamma * step if np.ndim(gamma) == 0 else gamma @ step)
        if self._projection is not None:
            theta = self._projection(theta)
        self._theta[:] = theta
        self._history.append(theta)
        return tau

    @property
    def state(self) -> dict[str, np.ndarray]:
        return {"theta": self.theta.copy()}

    def diagnostics(self) -> dict[str, np.ndarray]:
        """θ̂ after each control step (one row per step), as ``theta_hat`` in log.npz."""
        if self.kernel is not None:
            return {"theta_hat": self.kernel.history()}
        p = len(self._theta)
        return {"theta_hat": np.array(self._history).reshape(-1, p)}

    def projection_record(self) -> dict:
        """The projection's counts over the run: steps projected, most rounds, capped steps."""
        if self._projection is None:
            return {}
        if self.kernel is not None:
            record = dict(zip(("active_steps", "rounds_max", "capped_steps"),
                              (int(x) for x in self.kernel.projection_record())))
            return {"layer": self._projection.layer, **record}
        return self._projection.record()

    def diagnostics_summary(self) -> dict:
        out = {"theta_final": self.theta.tolist(), "theta_nominal": self.theta_nominal.tolist(),
               "projection": {"kind": self.projection, **self.projection_record()}}
        if self.true_parameters is not None:
            true = self.true_parameters
            scale = max(float(np.linalg.norm(true)), 1e-12)
            out["theta_true"] = true.tolist()
            out["relative_error_final"] = float(np.linalg.norm(self.theta - true) / scale)
            out["relative_error_nominal"] = float(
                np.linalg.norm(self.theta_nominal - true) / scale)
            # the identifiable part: the base parameters (no trajectory can tell the others)
            from stack.identification.regressor import base_parameters

            base = base_parameters(self.model, friction=False)
            true_b = base.of(true)
            scale_b = max(float(np.linalg.norm(true_b)), 1e-12)
            out["base_parameters"] = {
                "names": list(base.names),
                "true": true_b.tolist(), "final": base.of(self.theta).tolist(),
                "relative_error_final": float(np.linalg.norm(base.of(self.theta) - true_b)
                                              / scale_b),
                "relative_error_nominal": float(
                    np.linalg.norm(base.of(self.theta_nominal) - true_b) / scale_b)}
        return out


def excitation_gain(controller: AdaptiveComputedTorque, reference, rate=EXCITATION_RATE,
                    floor=EXCITATION_FLOOR, samples=EXCITATION_SAMPLES) -> np.ndarray:
    """Γ = rate · R⁻¹ with R the mean of Yᵀ K_D⁻¹ Y along ``reference`` (its q, v, a rows, at
    most ``samples`` of them evenly spaced), where Y(q_d, v_d, v_d, a_d) = Y_p(q_d, v_d, a_d);
    directions whose eigenvalue is below ``floor`` × the largest get the largest's gain
    (module docstring). ``rate`` [1/s]."""
    rate = float(rate)
    if not (rate > 0 and np.isfinite(rate)):
        raise InvalidArgument(f"the adaptation rate must be a positive number [1/s], got {rate}")
    model, data = controller.model, controller.data
    kd = controller.kd
    rows = np.unique(np.linspace(0, len(reference.q) - 1, min(samples, len(reference.q)))
                     .astype(int))
    R = np.zeros((len(controller.theta_nominal),) * 2)
    for k in rows:
        Y = pin.computeJointTorqueRegressor(model, data, reference.q[k], reference.v[k],
                                            reference.a[k])
        R += Y.T @ np.linalg.solve(kd, Y)
    R /= len(rows)
    R = 0.5 * (R + R.T)
    w, V = np.linalg.eigh(R)
    if not w[-1] > 0:
        raise InvalidArgument("--gamma excitation: the reference excites no parameter (it is "
                              "at rest, without gravity?); give a number")
    top = w[-1]
    # a direction the reference leaves (nearly) unexcited gets the smallest gain, not the
    # largest: off the reference it may be excited, and a gain of rate / (floor·w_max) there
    # ran the estimate away at coarse steps
    w = np.where(w >= floor * top, w, top)
    return rate * (V / w) @ V.T


def resolve_gamma(controller: AdaptiveComputedTorque, value, reference):
    """Γ from the user's choice: a positive number, ``"excitation"`` or ``"excitation:RATE"``
    (RATE [1/s], :func:`excitation_gain` along ``reference``)."""
    if isinstance(value, str):
        head, _, rate = value.partition(":")
        if head.strip() == "excitation":
            try:
                rate = float(rate) if rate.strip() else EXCITATION_RATE
            except ValueError:
                rate = float("nan")
            if not (rate > 0 and np.isfinite(rate)):
                raise InvalidArgument(f"--gamma {value!r}: the rate after 'excitation:' must be "
                                      "a positive number [1/s]")
            return excitation_gain(controller, reference, rate)
        try:
            value = float(value)
        except ValueError:
            raise InvalidArgument(f"--gamma {value!r}: give a positive number, 'excitation' or "
                                  "'excitation:RATE' (RATE in 1/s)") from None
    return value
