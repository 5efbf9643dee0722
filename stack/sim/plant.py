"""The simulated arm: forward dynamics by ABA on a possibly perturbed copy of the robot.

Friction (unknown to the controller unless ``--compensate-friction``)
    τ_f = b ⊙ v + c ⊙ sign(v), b [N·m·s/rad], c [N·m], per joint: given, or the URDF's
    ``<dynamics damping="b" friction="c"/>`` (:meth:`Friction.of` with ``"urdf"``). A
    compensating law adds b v + c tanh(v / SMOOTHING) (:meth:`Friction.model_torque`). By
    default the friction is part of the acceleration each integrator stage sees (explicit):
    at v = 0 the Coulomb term is zero (sign(0) = 0), so there is no stiction, a joint at rest
    under a torque below c starts to move, the Coulomb term can chatter around v = 0 by about
    c·dt/M per step, and a large b on a light link is unstable (dt < 2/λ_max(M⁻¹B)). With
    ``implicit_friction`` (semi-implicit or report integrator) the velocity step is backward
    Euler in the friction (:mod:`stack.sim.friction_step`): stable for any b, and a joint
    whose stopping impulse is within c·dt sticks.

Joint effects no rigid-body model has (:class:`JointEffects`, ``--joint-spring``,
    ``--torque-ripple``; unknown to every controller)
    τ_e = −K ⊙ (q − Q0) + A ⊙ sin(N ⊙ q), per joint: a spring K [N·m/rad] about Q0 [rad] (a
    cable, a gravity balancer) and a ripple of amplitude A [N·m] and N periods per radian
    [1/rad] (a gearbox's cogging). The joints feel τ + τ_e; arms with nq = nv only. It enters
    every acceleration the plant gives (rigid or with friction); ``energy`` leaves it out.

Torque saturation
    The applied torque is the command clipped to ±limit: the URDF's effort limits (``"urdf"``,
    times ``limit_scale``; joints with no limit stay unlimited), a user vector, or none. The
    velocity limits (``velocity_limit``, the same choices) are not enforced by the plant: a
    run is measured against them (:class:`~stack.model.limits.JointLimits`, ``Plant.limits``).

Joint position limits
    With ``position_limits=True`` a joint that crosses a finite limit is put back on it and its
    velocity into the limit is zeroed (a perfectly inelastic stop), after each step; off by
    default. Continuous joints have no limits.

Model mismatch
    ``Mismatch(mass_scale, payload)`` scales every link's (or each link's) mass and rotational
    inertia, and adds a point payload [kg] at the end-effector frame, in the plant's copy only.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
import pinocchio as pin

from stack._checks import as_vector
from stack.errors import InvalidArgument
from stack.model._pin import mass_matrix
from stack.model.limits import JointLimits, resolve_limit
from stack.model.robot import Robot

SMOOTHING = 0.01  # [rad/s]: the compensated Coulomb term is c·tanh(v / SMOOTHING)


@dataclass(frozen=True)
class Friction:
    b: np.ndarray  # viscous [N·m·s/rad]
    c: np.ndarray  # Coulomb [N·m]

    @classmethod
    def make(cls, nv: int, b=0.0, c=0.0) -> Friction:
        b = np.broadcast_to(np.asarray(b, dtype=float), (nv,)) if np.ndim(b) == 0 else b
        c = np.broadcast_to(np.asarray(c, dtype=float), (nv,)) if np.ndim(c) == 0 else c
        b, c = as_vector("friction b", b, nv), as_vector("friction c", c, nv)
        if np.any(b < 0) or np.any(c < 0):
            raise InvalidArgument(f"friction must be non-negative, got b = {b}, c = {c}")
        return cls(b.copy(), c.copy())

    @classmethod
    def of(cls, robot: Robot, friction) -> Friction:
        """``"urdf"``: the URDF's ``<dynamics damping friction>`` (Pinocchio's
        ``model.damping``, ``model.friction``; 0 where absent); else (b, c) as :meth:`make`."""
        if isinstance(friction, str):
            if friction != "urdf":
                raise InvalidArgument(f"friction {friction!r}: give 'urdf' or two values B C")
            return cls.make(robot.nv, robot.model.damping.copy(), robot.model.friction.copy())
        return cls.make(robot.nv, *friction)

    def torque(self, v: np.ndarray) -> np.ndarray:
        return self.b * v + self.c * np.sign(v)

    def model_torque(self, v: np.ndarray) -> np.ndarray:
        """What a controller compensates: b v + c tanh(v / SMOOTHING), the Coulomb term
        smoothed near v = 0 (a sign would chatter at rest)."""
        return self.b * v + self.c * np.tanh(v / SMOOTHING)

    @property
    def active(self) -> bool:
        return bool(np.any(self.b) or np.any(self.c))


@dataclass(frozen=True)
class JointEffects:
    """τ_e(q) = −K (q − Q0) + A sin(N q) per joint (module docstring); zeros: none."""

    k: np.ndarray  # spring stiffness [N·m/rad]
    q0: np.ndarray  # spring rest position [rad]
    amplitude: np.ndarray  # ripple amplitude [N·m]
    harmonic: np.ndarray  # ripple periods per radian N [1/rad]

    @classmethod
    def make(cls, nv: int, spring=None, ripple=None) -> JointEffects:
        """From ``spring`` = (K, Q0) and ``ripple`` = (A, N), each value a scalar (every
        joint) or one per joint; None: that effect off."""
        def vectors(flag, pair, names):
            if pair is None:
                return np.zeros(nv), np.zeros(nv)
            if len(pair) != 2:
                raise InvalidArgument(f"{flag} takes two values {names}, got {pair!r}")
            out = []
            for name, x in zip(names.split(), pair):
                x = np.full(nv, float(x)) if np.ndim(x) == 0 else x
                out.append(as_vector(f"{flag} {name}", x, nv).copy())
            return out

        k, q0 = vectors("--joint-spring", spring, "K Q0")
        a, n = vectors("--torque-ripple", ripple, "A N")
        if np.any(k < 0):
            raise InvalidArgument(f"--joint-spring K must be non-negative [N·m/rad], got {k}")
        return cls(k, q0, a, n)

    def torque(self, q: np.ndarray) -> np.ndarray:
        """τ_e(q) [N·m] (q [rad])."""
        return self.amplitude * np.sin(self.harmonic * q) - self.k * (q - self.q0)

    @property
    def active(self) -> bool:
        return bool(np.any(self.k) or np.any(self.amplitude))

    def settings(self) -> dict:
        """For a run's record (zeros: the effect is off)."""
        return {"joint_spring": {"k": self.k.tolist(), "q0": self.q0.tolist()},
                "torque_ripple": {"amplitude": self.amplitude.tolist(),
                                  "harmonic": self.harmonic.tolist()}}


@dataclass(frozen=True)
class Mismatch:
    mass_scale: float | tuple = 1.0  # scale of every link's inertia, or one per link
    payload: float = 0.0  # point mass at the end effector [kg]

    @property
    def active(self) -> bool:
        return np.any(np.asarray(self.mass_scale) != 1.0) or self.payload != 0.0


def perturbed_model(robot: Robot, mismatch: Mismatch) -> pin.Model:
    """A copy of ``robot.model`` with scaled link inertias and a payload at the end effector."""
    model = robot.model.copy()
    nlinks = model.njoints - 1
    scale = np.asarray(mismatch.mass_scale, dtype=float)
    scale = np.full(nlinks, float(scale)) if scale.ndim == 0 else scale
    if scale.shape != (nlinks,) or np.any(scale <= 0) or not np.all(np.isfinite(scale)):
        raise InvalidArgument(
            f"mass_scale must be positive, a scalar or {nlinks} values (one per link), "
            f"got {mismatch.mass_scale!r}"
        )
    for j in range(1, model.njoints):
        Y = model.inertias[j]
        s = scale[j - 1]
        model.inertias[j] = pin.Inertia(Y.mass * s, Y.lever, Y.inertia * s)
    if mismatch.payload < 0 or not np.isfinite(mismatch.payload):
        raise InvalidArgument(f"payload must be a non-negative mass [kg], got {mismatch.payload}")
    if mismatch.payload > 0:
        frame = model.frames[robot.ee_frame_id]
        point = pin.Inertia(mismatch.payload, np.zeros(3), np.zeros((3, 3)))
        model.appendBodyToJoint(frame.parentJoint, point, frame.placement)
    return model


def resolve_torque_limit(robot: Robot, torque_limit, scale: float = 1.0) -> np.ndarray | None:
    """``"urdf"`` → the effort limits × ``scale`` (inf where absent), None/"none" → None,
    else a vector [N·m]."""
    if torque_limit is None or (isinstance(torque_limit, str) and torque_limit == "none"):
        return None
    return resolve_limit("torque", torque_limit, robot.torque_limit, scale, robot.nv, "N·m")


class Plant:
    """The simulated arm: ``acceleration(q, v, τ)`` by ABA, friction, saturation, limits."""

    def __init__(
        self,
        robot: Robot,
        *,
        friction: Friction | None = None,
        torque_limit="urdf",
        mismatch: Mismatch | None = None,
        position_limits: bool = False,
        velocity_limit="urdf",
        limit_scale: float = 1.0,
        implicit_friction: bool = False,
        effects: JointEffects | None = None,
    ):
        self.robot = robot
        self.mismatch = mismatch or Mismatch()
        perturbed = perturbed_model(robot, self.mismatch)  # validates the mismatch, always
        self.model = perturbed if self.mismatch.active else robot.model
        self.data = self.model.createData()
        self.friction = friction or Friction.make(robot.nv)
        self._friction_on = self.friction.active
        self._b, self._c = self.friction.b, self.friction.c
        # the backward-Euler friction step after each rigid step, or None: friction explicit
        self.friction_step = None
        if implicit_friction:
            if not self._friction_on:
                raise InvalidArgument(
                    "--implicit-friction integrates the plant's friction, and this run has "
                    "none: give --friction urdf or --friction B C"
                )
            from stack.sim.friction_step import FrictionStep

            self.friction_step = FrictionStep(self._b, self._c)
        # acceleration(q, v, τ) [rad/s²] under the applied torque τ, friction subtracted (the
        # explicit form, whatever the integration); rigid_acceleration without the friction
        # (the rigid step before an implicit friction step)
        self.effects = effects or JointEffects.make(robot.nv)
        self._effects = self.effects.torque if self.effects.active else None
        if self._effects is not None and robot.nq != robot.nv:
            raise InvalidArgument("--joint-spring and --torque-ripple act on joint angles: "
                                  f"{robot.name!r} has continuous joints (nq != nv)")
        self.rigid_acceleration = (self._rigid_with_effects if self._effects is not None
                                   else partial(pin.aba, self.model, self.data))
        self.acceleration = (
            self._acceleration_with_friction if self._friction_on else self.rigid_acceleration
        )
        self.torque_limit = resolve_torque_limit(robot, torque_limit, limit_scale)
        # the limits a run is measured against (and a QP law keeps): the same torque limits
        self.limits = JointLimits.of(robot, torque=torque_limit, velocity=velocity_limit,
                                     scale=limit_scale)
        self.position_limits = position_limits
        # the collision pairs whose distances the run reports at every step (a
        # stack.collision.distance.Collision, set by the scenario), or None
        self.collision = None
        # q ⊕ dq on the configuration manifold: plain addition when nq = nv
        self.integrate = np.add if robot.nq == robot.nv else self._integrate_manifold
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        self._limited = (
            position_limits
            and robot.nq == robot.nv
            and bool(np.any(np.isfinite(lo) & (hi - lo < 1e10)))
        )

    def __repr__(self) -> str:
        return (
            f"Plant({self.robot.name!r}, friction={self._friction_on}, "
            f"torque_limit={'none' if self.torque_limit is None else self.torque_limit.tolist()}, "
            f"mismatch={self.mismatch})"
        )

    def _integrate_manifold(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        return pin.integrate(self.model, q, dq)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) of the plant's model [kg·m²], full and symmetric."""
        return mass_matrix(self.model, self.data, q)

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        limit = self.torque_limit
        return tau if limit is None else np.minimum(np.maximum(tau, -limit), limit)

    def _acceleration_with_friction(self, q, v, tau) -> np.ndarray:
        tau = tau - (self._b * v + self._c * np.sign(v))
        if self._effects is not None:
            tau = tau + self._effects(q)
        return pin.aba(self.model, self.data, q, v, tau)

    def _rigid_with_effects(self, q, v, tau) -> np.ndarray:
        return pin.aba(self.model, self.data, q, v, tau + self._effects(q))

    def enforce_limits(self, q: np.ndarray, v: np.ndarray) -> None:
        """Inelastic stop at finite joint limits (in place); no-op when limits are off."""
        if not self._limited:
            return
        lo, hi = self.model.lowerPositionLimit, self.model.upperPositionLimit
        below, above = q < lo, q > hi
        if below.any() or above.any():
            np.clip(q, lo, hi, out=q)
            v[below & (v < 0)] = 0.0
            v[above & (v > 0)] = 0.0

    def energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """Kinetic + potential energy of the plant's model [J]."""
        return float(
            pin.computeKineticEnergy(self.model, self.data, q, v)
            + pin.computePotentialEnergy(self.model, self.data, q)
        )
