"""An arm the catalogue does not know gets run defaults that work for its size and reach.

The arm is a hand-written planar 3-link chain (0.5 + 0.4 + 0.3 m, point-ish links) whose
limits are ±6.3 rad, so its home is q = 0: straight out, a singular configuration whose end
effector is at the very edge of the workspace. `track.py --urdf` with no other flag must
still run and track in task and joint space.
"""

import numpy as np
import pytest
from conftest import planar_chain_urdf

import stack
from stack.controllers import make_controller
from stack.controllers.posture import NullSpacePosture
from stack.errors import InvalidArgument
from stack.kinematics import reach
from stack.model.catalogue import GENERIC, INSIDE, RADIUS_OF_REACH
from stack.reference import Reference
from stack.scenario import Scenario, run
from stack.sim import simulate
from stack.task_space import TaskSpace

LENGTHS = (0.5, 0.4, 0.3)


@pytest.fixture(scope="module")
def chain_urdf(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "chain3.urdf"
    path.write_text(planar_chain_urdf(list(LENGTHS), [2.0, 1.5, 1.0], "chain3"))
    return path


def test_its_home_is_the_stretched_singular_configuration(chain_urdf):
    robot = stack.load_robot(chain_urdf)
    task = TaskSpace(robot)
    np.testing.assert_array_equal(robot.home, 0.0)
    assert task.kind == "planar"
    base, length = reach(task)
    assert length == pytest.approx(sum(LENGTHS), abs=1e-12)  # the reach: the chain's length
    np.testing.assert_allclose(np.linalg.norm(task.x(robot.home) - base), length, atol=1e-12)
    assert np.linalg.svd(task.jacobian(robot.home), compute_uv=False).min() < 1e-9


def test_default_task_run_tracks_a_circle_well_inside_the_workspace(chain_urdf):
    log, setup = run(Scenario(robot=str(chain_urdf), space="task"))
    circle = setup.trajectory
    base, length = reach(setup.task)
    assert setup.settings["trajectory"] == "circle"
    assert circle.radius == pytest.approx(RADIUS_OF_REACH * length)
    assert np.linalg.norm(circle.centre - base) == pytest.approx(INSIDE * length)
    distance = np.linalg.norm(log.x_ref - base, axis=1)  # the whole path inside the workspace
    assert distance.max() <= (INSIDE + RADIUS_OF_REACH) * length + 1e-9
    assert setup.settings["gains"] == {"kp": [100.0, 100.0], "kd": [20.0, 20.0]}
    np.testing.assert_allclose(setup.q0, setup.reference.q[0])  # started on the reference
    assert not log.diverged and log.t[-1] == 30.0
    e = np.linalg.norm(log.task_errors(), axis=1)
    assert np.sqrt(np.mean(e[log.t >= 2.0] ** 2)) < 2e-4  # [m]; measured 5.5e-5
    assert log.metrics()["task"]["final"] < 2e-4


def test_default_joint_run_tracks_a_sine_about_home(chain_urdf):
    log, setup = run(Scenario(robot=str(chain_urdf), space="joint"))
    assert setup.settings["trajectory"] == "sine"
    assert setup.settings["gains"] == {"kp": [100.0] * 3, "kd": [20.0] * 3}
    assert not log.diverged
    e = np.linalg.norm(log.q_ref - log.q, axis=1)
    assert np.sqrt(np.mean(e[log.t >= 2.0] ** 2)) < 1e-3  # [rad]; measured 2.1e-4


def test_the_generic_defaults_are_the_catalogued_arms_gains():
    from stack.model.catalogue import ARMS

    ur5 = ARMS["ur5"].defaults
    assert GENERIC.joint_gains == ur5.joint_gains and GENERIC.task_gains == ur5.task_gains
    assert GENERIC.posture_gains == ur5.posture_gains
    assert GENERIC.start("circle") == "ref" and GENERIC.start("sine") is None


def test_its_null_space_posture_keeps_the_reference_joints(chain_urdf):
    # Its posture follows the reference's joints (q_ref, v_ref), the IK solution inside the
    # limits. The fixed posture towards home q = 0 of the same run tracks the task as well, but
    # lets the self-motion rest where the M-weighted error vanishes, (I − J̄J)(q_home − q) = 0:
    # M weighs j3 by its inertia (M33/M11 = 0.03/1.38 here), so j3 is hardly held and winds to
    # 4.3 rad (measured 4.32; beyond ±3.1 rad on the arm). Measured with the reference:
    # |q − q_ref| ≤ 6.2 mrad, j3 ≤ 1.12 rad.
    log, setup = run(Scenario(robot=str(chain_urdf), space="task"))
    assert setup.settings["posture_target"] == "reference"
    assert np.abs(log.q - log.q_ref).max() < 0.03  # [rad]
    assert log.q[:, 2].max() < 1.5
    c = setup.controller
    home = make_controller("operational-space", setup.robot, setup.task, kp=c.kp, kd=c.kd,
                           kp_posture=c.posture.kp, kd_posture=c.posture.kd,
                           posture_target="home")
    fixed = simulate(home, setup.plant, setup.reference, setup.t, setup.q0, setup.v0,
                     task=setup.task)
    assert np.sqrt(np.mean(np.sum((fixed.x - fixed.x_ref) ** 2, axis=1))) < 3e-4  # it tracks
    assert fixed.q[:, 2].max() > 4.0  # [rad]: but j3 winds off the reference
    assert np.abs(fixed.q - fixed.q_ref).max() > 2.0


def test_the_reference_posture_vanishes_on_the_reference_and_leaves_the_task_alone(chain_urdf):
    # τ_p = Nᵀ M (Kp (q_ref − q) + Kd (v_ref − v)): zero at (q, v) = (q_ref, v_ref); elsewhere
    # J M⁻¹ τ_p = 0 (no task-space acceleration), to rounding
    robot = stack.load_robot(chain_urdf)
    task = TaskSpace(robot)
    law = make_controller("operational-space", robot, task, backend="python",
                          posture_target="reference")
    rng = np.random.default_rng(6)
    checked = 0
    for _ in range(10):
        q, v = rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 3)
        J = task.jacobian(q)
        if np.linalg.svd(J, compute_uv=False)[-1] < 0.1:
            continue
        on = Reference(q=q, v=v)
        assert np.abs(law._posture(q, v, J, on)).max() == 0.0
        off = Reference(q=q + rng.uniform(-0.5, 0.5, 3), v=v + rng.uniform(-0.5, 0.5, 3))
        tau = law._posture(q, v, J, off)
        assert np.abs(tau).max() > 0.1
        a = np.linalg.solve(robot.mass_matrix(q), tau)
        np.testing.assert_allclose(J @ a, 0.0, atol=1e-12 * np.abs(a).max())
        checked += 1
    assert checked >= 5  # draws away from singular configurations
    with pytest.raises(InvalidArgument, match=r"unknown posture target 'q0'; valid targets: "
                                              r"home, reference$"):
        NullSpacePosture(robot.home, np.eye(3), np.eye(3), robot.model, "q0")
