"""The report's experiments E1–E12 as scenarios (``--preset report-eN``), and the limits
presets of the QP laws (``--preset limits-…``).

Each uses the report's arm, gravity, initial state, gains, dt, duration, the ``report``
integrator and no torque limit, so each reproduces the report's own method to rounding error.
The report gives no gains for E3, E4 and E8; the choices are stated in ``PRESET_HELP``.
"""

from __future__ import annotations

import numpy as np

from stack.errors import UnknownName
from stack.scenario import Scenario

_REPORT = {"integrator": "report", "torque_limit": "none"}
_KINEMATIC = dict(
    robot="two_link_unit",
    space="joint",
    trajectory="report-cubic",
    q0="ref",
    q0_offset=-0.1,
    dt=0.1,
    duration=8.0,
    gravity=False,
    **_REPORT,
)
# the dynamics arm (two_link, the default) at the report's dt = 0.01 s for 30 s
_SINE = dict(space="joint", trajectory="report-sine", dt=0.01, duration=30.0, **_REPORT)
_CIRCLE = dict(space="task", trajectory="report-circle", dt=0.01, duration=30.0, **_REPORT)
_OFF_CIRCLE = [-np.pi / 4, np.pi / 3]

PRESETS: dict[str, dict] = {
    "report-e1": dict(_KINEMATIC, controller="kinematic-open"),
    "report-e2": dict(_KINEMATIC, controller="kinematic-p", kp=4.0),
    "report-e3": dict(_KINEMATIC, controller="kinematic-pi", kp=4.0, ki=1.0),
    "report-e4": dict(
        _KINEMATIC,
        space="task",
        controller="resolved-rate",
        trajectory="line",
        params={"start": [1.0, 1.0], "goal": [-1.0, 1.5], "tf": 8.0},
        kp=4.0,
    ),
    "report-e5": dict(
        _SINE,
        controller="feed-forward",
        gravity=False,
        q0=[0.0, np.pi / 3 - np.pi / 4],
        v0=[0.2 * np.pi / 2, 0.0],
    ),
    "report-e6": dict(_SINE, controller="computed-torque", kp=4.0, kd=4.0, q0=[0.0, np.pi / 12]),
    "report-e7": dict(
        _SINE,
        controller="pid-gravity",
        kp=4.0,
        kd=4.0,
        ki=4.0,
        q0=[0.0, np.pi / 3 - np.pi / 12],
        duration=15.0,
    ),
    "report-e8": dict(
        _CIRCLE, controller="backstepping", kp=4.0, kd=4.0, gravity=False, q0=_OFF_CIRCLE
    ),
    "report-e9": dict(_CIRCLE, controller="task-feed-forward", gravity=False, q0="ref", v0="ref"),
    "report-e10": dict(
        _CIRCLE, controller="operational-space", kp=4.0, kd=4.0, gravity=False, q0=_OFF_CIRCLE
    ),
    "report-e11": dict(_CIRCLE, controller="task-pd-gravity", kp=4.0, kd=4.0, q0=_OFF_CIRCLE),
    "report-e12": dict(
        _CIRCLE, controller="task-pid-gravity", kp=16.0, kd=8.0, ki=0.5, q0=_OFF_CIRCLE
    ),
}

# Limits as constraints (qp-* laws; --controller operational-space or computed-torque gives the
# classic law on the same run): started on a circle of 3 cm at 12 rad/s (0.36 m/s, 4.3 m/s²),
# with the URDF's effort and velocity limits × 0.3, so that the operational-space law
# saturates on every lap, not only while it converges
_LIMITS = dict(space="task", trajectory="circle", params={"omega": 12.0, "radius": 0.03},
               q0="ref", v0="ref", dt=0.002, duration=10.0, limit_scale=0.3,
               controller="qp-inverse-dynamics")
PRESETS.update({
    "limits-ur5-circle": dict(_LIMITS, robot="ur5"),
    "limits-panda-circle": dict(_LIMITS, robot="panda"),
    # a joint sine of 2.5 rad about home on joint 4, whose range is [−3.07, −0.07] rad
    "limits-panda-joint": dict(robot="panda", space="joint", trajectory="sine",
                               params={"amplitude": [0, 0, 0, 2.5, 0, 0, 0], "omega": 1.0},
                               dt=0.002, duration=10.0, controller="qp-computed-torque"),
})

# an unknown model: the report's E6 on a plant 30 % heavier with a 0.5 kg payload
# (--controller computed-torque --kp 4 --kd 4 for the classic law on the same plant)
PRESETS["adaptive-e6"] = dict(
    _SINE, controller="adaptive-computed-torque", kp=4.0, kd=10.0, q0=[0.0, np.pi / 12],
    mass_scale=1.3, payload=0.5,
)

# persistent excitation: the same unknown plant on a two-frequency sine that sweeps joint 1
# over ±1.5 rad, with Γ shaped by the reference (every excited direction at 0.2 1/s)
PRESETS["adaptive-pe"] = dict(
    space="joint", trajectory="sine",
    params={"amplitude": [1.5, 1.2], "omega": [2.0, 3.1]}, q0="ref", v0="ref",
    controller="adaptive-computed-torque", kp=4.0, kd=10.0, gamma="excitation",
    mass_scale=1.3, payload=0.5, dt=0.001, duration=60.0,
)

# stiff joint friction: xArm7's URDF <dynamics> (damping 2-10 N·m·s/rad, Coulomb 1 N·m on
# links down to 1.4e-4 kg·m²), which explicit integration cannot step at any practical dt,
# integrated implicitly (--compensate-friction reference | measured for the comparisons)
PRESETS["friction-xarm7"] = dict(
    robot="xarm7", space="joint", friction="urdf", implicit_friction=True,
    integrator="semi-implicit", dt=0.001, duration=10.0, controller="computed-torque",
)

# model predictive control (the mpc law, crocoddyl): the fast circle and limits of
# limits-panda-circle under CSQP's velocity and position constraints; the report's E6 (its arm,
# sine and start; computed torque there has Kp = Kd = 4); a UR5 point-to-point at 0.3× torque
PRESETS.update({
    "mpc-panda-circle": dict(_LIMITS, robot="panda", controller="mpc", mpc_solver="csqp"),
    "mpc-fast-circle": dict(_LIMITS, robot="panda", controller="mpc", mpc_solver="csqp",
                            params={"omega": 14.0, "radius": 0.05}, limit_scale=0.35,
                            v0=None, duration=3.0),
    "mpc-e6": dict(_SINE, controller="mpc", q0=[0.0, np.pi / 12]),
    "mpc-ur5-reach": dict(robot="ur5", space="joint", trajectory="min-jerk",
                          params={"goal": [1.0, -0.8, 1.2, -1.6, -1.2, 0.5], "tf": 1.0},
                          q0="ref", dt=0.002, duration=2.0, limit_scale=0.3, controller="mpc"),
})

# obstacles and self-collision (stack.collision; docs/obstacles.md): the Panda's default circle
# (centre (0.307, 0.1, 0.487) m, radius 0.1 m in the y-z plane, here at 0.5 rad/s: one lap in
# 12.6 s) past a 4 cm sphere 2 cm below its lowest point; the report's E10 (operational space,
# Kp = Kd = 4, g = 0) past a 5 cm sphere centred on its circle (a disc in the arm's x-z plane);
# the Panda folding its elbow (joint 4 to -3.0 rad, joint 2 upright) until its fingers reach
# link 1 (hull distance -3 cm at the goal), by computed torque on a minimum-jerk path in 2 s
PRESETS.update({
    "obstacle-panda-circle": dict(robot="panda", space="task", trajectory="circle",
                                  params={"omega": 0.5}, duration=14.0,
                                  obstacles=("sphere:0.3069,0.1,0.367,0.04",)),
    "obstacle-2dof": dict(_CIRCLE, controller="operational-space", kp=4.0, kd=4.0,
                          gravity=False, q0=_OFF_CIRCLE, obstacles=("sphere:0.7,0,0.4,0.05",)),
    "self-collision-panda": dict(robot="panda", space="joint", trajectory="min-jerk",
                                 params={"goal": [0.0, 0.0, 0.0, -3.0, 0.0, np.pi / 2,
                                                  np.pi / 4], "tf": 2.0},
                                 q0="ref", dt=0.002, duration=3.0,
                                 controller="computed-torque", self_collision=True),
})

# learning-based computed torque (docs/learning.md): E6's arm, sine, start and unknown plant
# (30 % heavier, a 0.5 kg payload) with what no rigid-body model has, a joint spring and a
# torque ripple; gains Kp = 100 1/s², Kd = 20 1/s (E6's 4, 4 leave this plant 1.4 rad off).
# Computed torque on the nominal model; --model-urdf IDENTIFIED for the identified one;
# --controller learned-computed-torque --residual DIR for the learned law
PRESETS["learning-e6"] = dict(
    _SINE, controller="computed-torque", kp=100.0, kd=20.0, q0=[0.0, np.pi / 12],
    mass_scale=1.3, payload=0.5, joint_spring=([3.0, 1.5], 0.0), torque_ripple=([0.5, 0.3], 4.0),
)

PRESET_HELP = {
    "obstacle-panda-circle": "Panda's default circle (at 0.5 rad/s) past a 4 cm sphere in its "
                             "path: operational space runs into it (metrics.collision)",
    "obstacle-2dof": "the report's E10 past a 5 cm disc centred on its circle: operational "
                     "space runs through it",
    "self-collision-panda": "Panda folding its elbow onto itself (min-jerk to joint 4 at -3.0 "
                            "rad): computed torque drives its fingers into link 1",
    "report-e1": "kinematic open loop on the unit arm: the 0.1 rad offset stays",
    "report-e2": "kinematic P, λ = 4: the offset shrinks by (1 − λ dt) = 0.6 per step",
    "report-e3": "kinematic PI (gains not in the report: Kp = 4, Ki = 1 [1/s²])",
    "report-e4": "resolved-rate task control, Γ = 4 (not in the report), line (1, 1) → (−1, 1.5) m",
    "report-e5": "feed-forward inverse dynamics, g = 0, started on the sine: slow drift",
    "report-e6": "computed torque, Kp = Kd = 4, g = 9.81: converges to the sine",
    "report-e7": "joint PID + gravity, Kp = Kd = Ki = 4, 15 s: error almost zero",
    "report-e8": "backstepping, k1 = k2 = 4 [1/s] (not in the report), g = 0: V decreases",
    "report-e9": "task feed-forward inverse dynamics on the circle, g = 0, started on it",
    "report-e10": "task-space computed torque, Kp = Kd = 4, g = 0: converges to the circle",
    "report-e11": "task PD + gravity compensation, Kp = Kd = 4: a tracking lag remains",
    "report-e12": "task PID + gravity, Kp = 16, Kd = 8, Ki = 0.5: smaller lag, integral winds up",
    "limits-ur5-circle": "UR5, limits × 0.3, a 3 cm circle at 12 rad/s: QP inverse dynamics "
                         "(operational space saturates on every lap)",
    "limits-panda-circle": "Panda, limits × 0.3, a 3 cm circle at 12 rad/s: QP inverse "
                           "dynamics (operational space saturates and breaks its velocity "
                           "limits)",
    "limits-panda-joint": "Panda joint 4 asked 2.5 rad about home, past both of its position "
                          "limits: QP computed torque stops it at them",
    "friction-xarm7": "xArm7 with its URDF friction, integrated implicitly: computed torque "
                      "leaves the light joints stuck; --compensate-friction reference frees "
                      "them",
    "mpc-panda-circle": "limits-panda-circle by model predictive control: CSQP under the "
                        "torque, velocity and position limits, 25 knots of 10 ms",
    "mpc-fast-circle": "a faster Panda circle (r 5 cm, ω 14 rad/s, limits at 0.35×) by "
                       "model predictive control (CSQP), from rest on the circle: a one-step "
                       "law's greedy optimum falls behind there",
    "mpc-e6": "E6's arm, sine and start by model predictive control (Box-FDDP, 25 knots of "
              "20 ms); computed torque (Kp = Kd = 4) is report-e6",
    "mpc-ur5-reach": "UR5 point-to-point (minimum jerk in 1 s) at 0.3× torque by model "
                     "predictive control (Box-FDDP): the plan sees the torque limits coming",
    "adaptive-pe": "the same plant on a two-frequency sine, Γ shaped by its excitation: the "
                   "estimate converges to the plant's parameters",
    "learning-e6": "E6's arm and sine on a plant 30 % heavier with a 0.5 kg payload, a joint "
                   "spring (K = 3, 1.5 N·m/rad) and a torque ripple (0.5, 0.3 N·m, 4/rad): "
                   "computed torque (Kp = 100, Kd = 20); the learned law in docs/learning.md",
    "adaptive-e6": "E6 on a plant 30 % heavier with a 0.5 kg payload: adaptive computed torque "
                   "(Λ = 4 1/s, K_D = 10 N·m·s/rad) estimates the parameters online",
}


def preset(name: str) -> Scenario:
    """The scenario of preset ``name``; raises UnknownName listing the presets."""
    if name not in PRESETS:
        raise UnknownName("preset", name, PRESETS)
    return Scenario(preset=name, **PRESETS[name])
