"""``qp-resolved-rate`` against pink (``pink.solve_ik``) on the same arm, task and limits.

Our law (stack/controllers/qp.py, :class:`QPResolvedRate`), decision variable q̇ [rad/s]:

    min ½‖J q̇ − (ẋ_d + Kp e)‖² + ½ λ‖q̇‖²,   e = x_d − x (world position of the task frame),
    s.t. max(−v_max', (q_min' − q)/dt) ≤ q̇ ≤ min(v_max', (q_max' − q)/dt)

with J the 3 × nv LOCAL_WORLD_ALIGNED linear frame Jacobian and the primed limits
``controller.kept`` (the URDF limits tightened by MARGIN).

Pink (pin-pink 4.4: pink/solve_ik.py, pink/tasks/task.py, pink/limits/*.py), decision
variable Δq = q̇ dt [rad]:

    min ½‖W (J_p Δq + α e_p)‖² + ½ μ‖Δq‖²   (Task.compute_qp_objective, build_ik:
                                              H = JᵀWᵀWJ + μ I, c = α e_pᵀ WᵀW J)
    s.t. g_c (q_min ⊖ q) ≤ Δq ≤ g_c (q_max ⊖ q)   (ConfigurationLimit, as G Δq ≤ h rows)
         −dt v_max ≤ Δq ≤ dt v_max              (VelocityLimit)

and solve_ik returns Δq / dt. The two are made the same problem by:

- a custom :class:`pink.tasks.Task` (``WorldPositionTask``) with e_p = x − x_d (pink's error
  is what the task drives to zero, J_p Δq = −α e_p, so it has the opposite sign of ours) and
  J_p = our J (d e_p / dq); cost None (W = I), lm_damping 0, gain α = Kp dt. Then
  ½‖J Δq + α e_p‖² = dt² · ½‖J q̇ − Kp e‖² (ẋ_d = 0 in every state here);
- pink's damping μ = our λ: ½ μ‖Δq‖² = dt² · ½ λ‖q̇‖², the same factor dt², so pink's cost is
  dt² times ours (in Δq coordinates: H_pink = H_ours and c_pink = dt g_ours, checked below);
- a copy of the model whose position and velocity limits are ``controller.kept``'s, with
  ``ConfigurationLimit(model, config_limit_gain=1.0)`` (on revolute joints q_max ⊖ q =
  q_max − q) and ``VelocityLimit(model)``: the rows of G Δq ≤ h are then exactly
  dt·lo ≤ Δq ≤ dt·hi (checked below, before any solver runs);
- ProxQP through qpsolvers with eps_abs = 1e-12, eps_rel = 0 (forwarded by solve_ik): with
  ProxQP's default eps_abs = 1e-5 the two solutions differ by up to ~1e-3 rad/s where bounds
  are active (the cost is scaled by dt² = 1e-4 and λ = 1e-6 is a weak regularisation), so the
  default is not an accurate enough reference for a 1e-6 rad/s comparison.

The states: (a) home, target 2 cm away (no bound active: ours is damped least squares,
compared with the closed form too); (b) commanded velocity beyond v_max' (a velocity bound
active); (c) a joint 1e-3 rad from a position limit with the target pulling it on (that
position bound active); and a closed-loop rollout into a limit. Each asserts that the bound it
is about really is active, from bounds computed here from the limits, not read from the law.

Along a closed-loop run the law's own q̇, warm-started from the previous step's ProxQP
solution, was up to ~1e-4 rad/s from pink's (ProxQP stops on KKT residuals of 1e-10, and the
self-motion's curvature is only the damping, 1e-6); the law now polishes ProxQP's solution on
its active set (``stack.controllers.qp.polish_box``), and the run matches pink to 1e-6.
"""

from __future__ import annotations

import numpy as np

# pin-pink (and qpsolvers with it) is in the test extra: a missing one is an error here, not a
# skip, so that the comparison cannot drop out of CI unnoticed
import pink  # noqa: E402
import pinocchio as pin
import pytest
import qpsolvers  # noqa: E402
from pink.limits import ConfigurationLimit, VelocityLimit  # noqa: E402
from pink.tasks import Task  # noqa: E402

import stack
from stack.controllers.qp import MARGIN
from stack.controllers.registry import make_controller
from stack.reference import Reference
from stack.task_space import TaskSpace

assert "proxqp" in qpsolvers.available_solvers, "qpsolvers finds no proxqp (proxsuite) backend"

DT = 0.01  # control period [s]
TOL = 1e-6  # |q̇_ours − q̇_pink| [rad/s]
LAMBDA = 1e-6  # the law's default damping λ, given to pink as its damping μ
PINK_SOLVER = {"eps_abs": 1e-12, "eps_rel": 0.0}  # ProxQP settings forwarded by solve_ik
ROBOTS = ("ur5", "panda")
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
DIRECTION = np.array([1.0, -1.0, 1.0]) / np.sqrt(3.0)  # a target offset not along an axis


class WorldPositionTask(Task):
    """Position of one frame in the world frame: e_p = x − x_d, J_p its LOCAL_WORLD_ALIGNED
    linear Jacobian (d e_p / dq). Pink drives J_p Δq = −α e_p."""

    def __init__(self, frame_id: int, target: np.ndarray, gain: float):
        super().__init__(cost=None, gain=gain, lm_damping=0.0)
        self.frame_id = frame_id
        self.target = np.asarray(target, dtype=float).copy()

    def compute_error(self, configuration) -> np.ndarray:
        return configuration.data.oMf[self.frame_id].translation - self.target

    def compute_jacobian(self, configuration) -> np.ndarray:
        return pin.computeFrameJacobian(configuration.model, configuration.data,
                                        configuration.q, self.frame_id, LWA)[:3]

    def __repr__(self) -> str:
        return f"WorldPositionTask(frame_id={self.frame_id}, gain={self.gain})"


class Pink:
    """Pink's side of one comparison: a model copy carrying the controller's kept limits."""

    def __init__(self, controller):
        kept = controller.kept
        model = controller.model.copy()
        model.lowerPositionLimit = kept.q_min.copy()
        model.upperPositionLimit = kept.q_max.copy()
        model.velocityLimit = kept.v_max.copy()
        self.model, self.data = model, model.createData()
        self.limits = [ConfigurationLimit(model, config_limit_gain=1.0), VelocityLimit(model)]
        self.frame_id = controller.task.frame_id
        assert controller.damping == LAMBDA
        self.damping = LAMBDA
        assert len(self.limits[0].indices) == model.nv  # every joint position-limited
        assert len(self.limits[1].indices) == model.nv  # and velocity-limited

    def configuration(self, q):
        return pink.Configuration(self.model, self.data, q)

    def task(self, x_d, kp):
        return WorldPositionTask(self.frame_id, x_d, gain=kp * DT)

    def problem(self, q, x_d, kp):
        return pink.build_ik(self.configuration(q), [self.task(x_d, kp)], DT,
                             damping=self.damping, limits=self.limits)

    def qdot(self, q, x_d, kp) -> np.ndarray:
        return pink.solve_ik(self.configuration(q), [self.task(x_d, kp)], DT, solver="proxqp",
                             damping=self.damping, limits=self.limits, **PINK_SOLVER)


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return stack.load_robot(request.param)


def law(robot, kp):
    c = make_controller("qp-resolved-rate", robot, TaskSpace(robot), kp=kp)
    c.reset(DT)
    return c


def ours(c, q, x_d) -> np.ndarray:
    zero = np.zeros(c.robot.nv)
    ref = Reference(c.robot.home, zero, zero, x_d, np.zeros(3), np.zeros(3))
    return np.array(c.step(0.0, q, zero, ref), dtype=float)


def box(c, q):
    """(lo, hi) of q̇ computed here from the kept limits, and the position-only bounds."""
    k = c.kept
    pos_lo, pos_hi = (k.q_min - q) / DT, (k.q_max - q) / DT
    return np.maximum(-k.v_max, pos_lo), np.minimum(k.v_max, pos_hi), pos_lo, pos_hi


def unconstrained(c, q, x_d, kp):
    """J-damped least squares (JᵀJ + λI)⁻¹ Jᵀ Kp e, the cost's minimiser."""
    J = pin.computeFrameJacobian(c.model, c.model.createData(), q, c.task.frame_id, LWA)[:3]
    e = x_d - c.task.x(q)
    return np.linalg.solve(J.T @ J + LAMBDA * np.eye(c.robot.nv), J.T @ (kp * e)), J


def compare(c, q, x_d, kp):
    """Our q̇, pink's, and the asserted agreement; returns both."""
    mine = ours(c, q, x_d)
    theirs = Pink(c).qdot(q, x_d, kp)
    lo, hi, _, _ = box(c, q)
    assert np.all(mine >= lo) and np.all(mine <= hi)  # ours is feasible, exactly
    np.testing.assert_allclose(mine, theirs, rtol=0, atol=TOL)
    return mine, theirs


# the states (a), (b), (c): (kp [1/s], target offset [m]) from home, and for (c) the joint, the
# side of its range, its distance to the kept limit [rad] and how far the target pulls [rad]
VELOCITY_CASES = [(100.0, 0.2), (4.0, 1.5)]
POSITION_CASES = {"ur5": [(0, +1), (2, +1), (1, -1)], "panda": [(0, +1), (3, +1), (5, -1)]}
NEAR = 1e-3  # [rad] from the kept limit
PULL = 0.3  # [rad] of the joint's own motion the target asks for


def near_limit_state(c, joint, side):
    """q: home with ``joint`` NEAR from its kept limit on ``side``; x_d: the task-space
    displacement of moving that joint PULL further, x + J_j · side · PULL."""
    k = c.kept
    q = c.robot.home.copy()
    q[joint] = k.q_max[joint] - NEAR if side > 0 else k.q_min[joint] + NEAR
    J = pin.computeFrameJacobian(c.model, c.model.createData(), q, c.task.frame_id, LWA)[:3]
    return q, c.task.x(q) + J[:, joint] * side * PULL


def test_kept_limits_are_the_urdf_limits_tightened(robot):
    """What both sides are given: the URDF limits with MARGIN of the range and of v_max off."""
    c = law(robot, 4.0)
    m = robot.model
    span = m.upperPositionLimit - m.lowerPositionLimit
    np.testing.assert_allclose(c.kept.q_min, m.lowerPositionLimit + MARGIN * span, atol=1e-12)
    np.testing.assert_allclose(c.kept.q_max, m.upperPositionLimit - MARGIN * span, atol=1e-12)
    np.testing.assert_allclose(c.kept.v_max, m.velocityLimit * (1 - MARGIN), atol=1e-12)
    assert 0 < MARGIN < 0.01


def all_states(robot):
    c = law(robot, 4.0)
    home = robot.home.copy()
    x0 = c.task.x(home)
    states = [("a", 4.0, home, x0 + 0.02 * DIRECTION)]
    states += [("b", kp, home, x0 + off * DIRECTION) for kp, off in VELOCITY_CASES]
    for joint, side in POSITION_CASES[robot.name]:
        q, x_d = near_limit_state(c, joint, side)
        states.append(("c", 4.0, q, x_d))
    return states


def test_pink_problem_is_ours_scaled(robot):
    """Before any solver: pink's QP (build_ik) in Δq = q̇ dt is ours in q̇ with the cost scaled
    by dt² (H_pink = H, c_pink = dt·g) and the same bounds (G Δq ≤ h ⇔ dt·lo ≤ Δq ≤ dt·hi)."""
    nv = robot.nv
    for _, kp, q, x_d in all_states(robot):
        c = law(robot, kp)
        ours(c, q, x_d)
        H, g = c.last.H, c.last.g
        problem = Pink(c).problem(q, x_d, kp)
        np.testing.assert_allclose(problem.P, H, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(problem.q, DT * g, rtol=1e-12, atol=1e-14)
        # G stacks [I; −I] (configuration) then [I; −I] (velocity)
        eye = np.eye(nv)
        np.testing.assert_array_equal(problem.G, np.vstack([eye, -eye, eye, -eye]))
        h = problem.h
        upper = np.minimum(h[:nv], h[2 * nv: 3 * nv])
        lower = np.maximum(-h[nv: 2 * nv], -h[3 * nv:])
        lo, hi, _, _ = box(c, q)
        np.testing.assert_allclose(upper / DT, hi, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(lower / DT, lo, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(c.last.lb, lo, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(c.last.ub, hi, rtol=1e-12, atol=1e-9)


def test_a_home_no_bound_active(robot):
    """(a) Home, target 2 cm away: no bound binds, ours is J-damped least squares (the closed
    form, without ProxQP), and pink agrees."""
    c = law(robot, 4.0)
    q = robot.home.copy()
    x_d = c.task.x(q) + 0.02 * DIRECTION
    mine, _ = compare(c, q, x_d, 4.0)
    free, _ = unconstrained(c, q, x_d, 4.0)
    np.testing.assert_allclose(mine, free, rtol=0, atol=1e-10)
    lo, hi, _, _ = box(c, q)
    assert np.all(mine > lo + 0.1) and np.all(mine < hi - 0.1)  # far from every bound
    assert c.last.z is None  # the cost's minimiser taken, no solve


@pytest.mark.parametrize("kp, offset", VELOCITY_CASES)
def test_b_velocity_bound_active(robot, kp, offset):
    """(b) The commanded velocity exceeds v_max': a velocity bound is active (q̇_i = ±v_max'
    with the position bounds far), the unconstrained minimiser is infeasible, pink agrees."""
    c = law(robot, kp)
    q = robot.home.copy()
    x_d = c.task.x(q) + offset * DIRECTION
    free, _ = unconstrained(c, q, x_d, kp)
    v_max = c.kept.v_max
    assert np.any(np.abs(free) > v_max)  # the state is what it should be
    mine, _ = compare(c, q, x_d, kp)
    lo, hi, pos_lo, pos_hi = box(c, q)
    at_velocity = np.isclose(mine, v_max, rtol=0, atol=1e-9) | np.isclose(
        mine, -v_max, rtol=0, atol=1e-9)
    assert at_velocity.any()
    assert np.all(pos_hi > v_max + 1) and np.all(pos_lo < -v_max - 1)  # positions far
    # the law's own record agrees: solved by ProxQP, with multipliers on the bounds
    assert c.last.z is not None and np.any(np.abs(c.last.z) > 1e-9)
    assert np.any(np.isclose(mine, c.last.lb, rtol=0, atol=1e-9)
                  | np.isclose(mine, c.last.ub, rtol=0, atol=1e-9))
    assert np.linalg.norm(mine - free) > 0.1


@pytest.mark.parametrize("case", range(3))
def test_c_position_bound_active(robot, case):
    """(c) A joint 1e-3 rad from a kept position limit, the target pulling it on: its bound
    (q_lim' − q)/dt = ±0.1 rad/s, below v_max', is active, and pink agrees."""
    joint, side = POSITION_CASES[robot.name][case]
    c = law(robot, 4.0)
    q, x_d = near_limit_state(c, joint, side)
    free, _ = unconstrained(c, q, x_d, 4.0)
    lo, hi, pos_lo, pos_hi = box(c, q)
    bound = pos_hi[joint] if side > 0 else pos_lo[joint]
    assert abs(bound) == pytest.approx(NEAR / DT) and abs(bound) < c.kept.v_max[joint]
    assert side * free[joint] > side * bound + 0.1  # the minimiser would pass the limit
    mine, theirs = compare(c, q, x_d, 4.0)
    # on the bound to TOL: ProxQP (ours and pink's alike) may stop up to ~2e-7 rad/s inside
    # an active bound (its stopping test is on residuals, not on complementarity)
    assert mine[joint] == pytest.approx(bound, abs=TOL)
    assert theirs[joint] == pytest.approx(bound, abs=TOL)
    assert (hi if side > 0 else lo)[joint] == bound  # the position bound, not the velocity
    # q + q̇ dt lands on the kept limit (to TOL·dt), never beyond
    limit = c.kept.q_max[joint] if side > 0 else c.kept.q_min[joint]
    assert q[joint] + mine[joint] * DT == pytest.approx(limit, abs=TOL * DT)
    assert side * (q[joint] + mine[joint] * DT - limit) <= 1e-15
    assert c.last.z is not None and abs(c.last.z[joint]) > 1e-9


def rollout_start(c):
    """Joint 0 0.05 rad from its kept upper limit, the target 0.5 rad of its motion on."""
    q = c.robot.home.copy()
    q[0] = c.kept.q_max[0] - 0.05
    J = pin.computeFrameJacobian(c.model, c.model.createData(), q, c.task.frame_id, LWA)[:3]
    return q, c.task.x(q) + J[:, 0] * 0.5


ROLLOUT_STEPS = 60


def test_closed_loop_rollout_into_a_limit(robot):
    """Along one closed-loop run (q ← q + q̇ dt with our q̇; nothing is timed) joint 0 reaches
    its kept upper limit and stays on it, never beyond; at every state of the run a law built
    afresh (ProxQP cold-started, as pink's solve is) agrees with pink to TOL, including the
    states on the limit (bound (q_max' − q)/dt = 0), and so does the run's own law,
    warm-started from the step before."""
    kp = 4.0
    c = law(robot, kp)
    other = Pink(c)
    q, x_d = rollout_start(c)
    at_limit = 0
    for _ in range(ROLLOUT_STEPS):
        mine = ours(c, q, x_d)
        lo, hi, _, _ = box(c, q)
        assert np.all(mine >= lo) and np.all(mine <= hi)
        theirs = other.qdot(q, x_d, kp)
        np.testing.assert_allclose(ours(law(robot, kp), q, x_d), theirs, rtol=0, atol=TOL)
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=TOL)  # warm-started
        q = q + mine * DT
        assert q[0] <= c.kept.q_max[0] + 1e-12
        at_limit += q[0] >= c.kept.q_max[0] - 1e-9
    assert at_limit >= 10  # the position bound was active for a good part of the run


def benchmark_states(robot):
    """The problems timed against pink (outside the tests): (a), (b) with kp = 100 and the
    first (c) state, each as (kp, q, x_d)."""
    c = law(robot, 4.0)
    home = robot.home.copy()
    x0 = c.task.x(home)
    q_c, x_c = near_limit_state(c, *POSITION_CASES[robot.name][0])
    return [(4.0, home, x0 + 0.02 * DIRECTION), (100.0, home, x0 + 0.2 * DIRECTION),
            (4.0, q_c, x_c)]


def test_benchmark_calls_agree(robot):
    """The benchmark's calls, without any timing: 300 repeated calls of our step on one state
    (each warm-started from the same problem's solution) and of pink's solve_ik all give the
    first call's q̇, and that is pink's to TOL."""
    for kp, q, x_d in benchmark_states(robot):
        c = law(robot, kp)
        other = Pink(c)
        first = ours(c, q, x_d)
        np.testing.assert_allclose(first, other.qdot(q, x_d, kp), rtol=0, atol=TOL)
        spread = max(float(np.abs(ours(c, q, x_d) - first).max()) for _ in range(300))
        assert spread <= 1e-9
        configuration, task = other.configuration(q), other.task(x_d, kp)
        for _ in range(300):
            v = pink.solve_ik(configuration, [task], DT, solver="proxqp",
                              damping=other.damping, limits=other.limits, **PINK_SOLVER)
            assert np.abs(v - first).max() <= TOL
