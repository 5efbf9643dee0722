"""One step of the plant's equations with the command held over the step (zero-order hold).

``report``         the report's scheme: a = f(q, v, u); v⁺ = v + a dt; q⁺ = q ⊕ (v dt + ½ a dt²)
``semi-implicit``  symplectic Euler: v⁺ = v + a dt; q⁺ = q ⊕ v⁺ dt
``rk4``            classical fourth-order Runge–Kutta on (q, v)
With implicit friction (``Plant(implicit_friction=True)``, :func:`step_of`; semi-implicit and
report only) the velocity step is backward Euler in the friction. For a kinematic plant (the
command is the joint velocity q̇) every scheme is q⁺ = q ⊕ q̇ dt,
the report's kinematic update. ⊕ is pin.integrate, plain addition when nq = nv (every joint
is a vector space: revolute with limits, prismatic).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

INTEGRATORS = ("report", "semi-implicit", "rk4")


def step_report(plant, q, v, tau, dt):
    a = plant.acceleration(q, v, tau)
    return plant.integrate(q, v * dt + (0.5 * dt * dt) * a), v + a * dt


def step_semi_implicit(plant, q, v, tau, dt):
    v_next = v + plant.acceleration(q, v, tau) * dt
    return plant.integrate(q, v_next * dt), v_next


def step_rk4(plant, q, v, tau, dt):
    integrate, f = plant.integrate, plant.acceleration
    h = 0.5 * dt
    a1 = f(q, v, tau)
    v2 = v + h * a1
    a2 = f(integrate(q, h * v), v2, tau)
    v3 = v + h * a2
    a3 = f(integrate(q, h * v2), v3, tau)
    v4 = v + dt * a3
    a4 = f(integrate(q, dt * v3), v4, tau)
    dq = (dt / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
    return integrate(q, dq), v + (dt / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)


STEPS = {"report": step_report, "semi-implicit": step_semi_implicit, "rk4": step_rk4}


# the schemes the implicit friction step combines with (RK4's stages would see the rigid
# step's velocities, which a large compensated viscous torque makes many times the arm's)
IMPLICIT_FRICTION_INTEGRATORS = ("semi-implicit", "report")


def step_of(plant, integrator: str):
    """The step function of ``integrator`` for ``plant``: the scheme itself, or with the
    plant's implicit friction (``plant.friction_step``):

    ``semi-implicit``  v* = v + dt·a(q, v, τ) without friction, v⁺ = friction step of v* under
                       M(q), q⁺ = q ⊕ v⁺ dt. As M(q) v* = M(q) v + dt (τ − n), v⁺ solves
                       (M + dt B) v⁺ = M v + dt (τ − n) − f: backward Euler in the friction,
                       explicit in the rest.
    ``report``         the same v⁺, and q⁺ = q ⊕ ½ (v + v⁺) dt (the report's v dt + ½ a dt²
                       with a = (v⁺ − v)/dt).
    """
    if plant.friction_step is None:
        return STEPS[integrator]
    if integrator not in IMPLICIT_FRICTION_INTEGRATORS:
        from stack.errors import InvalidArgument

        raise InvalidArgument(
            f"--implicit-friction works with --integrator "
            f"{' or '.join(IMPLICIT_FRICTION_INTEGRATORS)}, not {integrator}"
        )
    friction, trapezoid = plant.friction_step, integrator == "report"

    def with_friction(plant, q, v, tau, dt):
        v_rigid = v + plant.rigid_acceleration(q, v, tau) * dt
        v_next = friction(plant.mass_matrix(q), v_rigid, dt)
        return plant.integrate(q, (0.5 * (v + v_next) if trapezoid else v_next) * dt), v_next

    return with_friction


def step_kinematic(model, q: np.ndarray, qdot: np.ndarray, dt: float) -> np.ndarray:
    return pin.integrate(model, q, qdot * dt)
