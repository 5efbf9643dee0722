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
from stack.catalogue import GENERIC, INSIDE, RADIUS_OF_REACH
from stack.kinematics import reach
from stack.scenario import Scenario, run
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
    assert np.sqrt(np.mean(e[log.t >= 2.0] ** 2)) < 2e-4  # [m]; measured 9e-5
    assert log.metrics()["task"]["final"] < 2e-4


def test_default_joint_run_tracks_a_sine_about_home(chain_urdf):
    log, setup = run(Scenario(robot=str(chain_urdf), space="joint"))
    assert setup.settings["trajectory"] == "sine"
    assert setup.settings["gains"] == {"kp": [100.0] * 3, "kd": [20.0] * 3}
    assert not log.diverged
    e = np.linalg.norm(log.q_ref - log.q, axis=1)
    assert np.sqrt(np.mean(e[log.t >= 2.0] ** 2)) < 1e-3  # [rad]; measured 2.1e-4


def test_the_generic_defaults_are_the_catalogued_arms_gains():
    from stack.catalogue import ARMS

    ur5 = ARMS["ur5"].defaults
    assert GENERIC.joint_gains == ur5.joint_gains and GENERIC.task_gains == ur5.task_gains
    assert GENERIC.posture_gains == ur5.posture_gains
    assert GENERIC.start("circle") == "ref" and GENERIC.start("sine") is None
