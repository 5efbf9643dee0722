"""The compiled law bodies (laws.cpp) against the Python ones, which are the reference."""

import numpy as np
import pinocchio as pin
import pytest

import stack
from stack.controllers import CONTROLLERS, Reference, compiled, make_controller
from stack.errors import InvalidArgument
from stack.presets import preset
from stack.scenario import build, run
from stack.task_space import TaskSpace

RTOL = 1e-10  # of max(1, |command|): the two bodies differ only in rounding (seen: ≤ 6e-14)


def test_the_compiled_bodies_are_built_and_bound(two_link, two_link_task):
    assert compiled.LAWS is not None, compiled.UNAVAILABLE
    for name in CONTROLLERS:
        c = make_controller(name, two_link, two_link_task)
        assert c.compiled == (name in compiled.COMPILED_LAWS), name
        # the instance's compute is the C++ method exactly when compiled
        assert ("compute" in vars(c)) == c.compiled
    assert set(compiled.COMPILED_LAWS) <= set(CONTROLLERS)


@pytest.fixture(scope="module")
def arms(three_link, tmp_path_factory):
    continuous = tmp_path_factory.mktemp("urdf") / "two_link_continuous.urdf"
    shipped = stack.catalogue.shipped_urdf_dir() / "two_link.urdf"
    continuous.write_text(shipped.read_text().replace('type="revolute"', 'type="continuous"'))
    return {
        "two_link": stack.load_robot("two_link"),
        "two_link_continuous": stack.load_robot(continuous),  # nq = 4 ≠ nv = 2
        "three_link": three_link,
        "ur5": stack.load_robot("ur5"),
        "panda": stack.load_robot("panda"),
    }


CASES = [
    ("two_link", None),
    ("two_link_continuous", None),  # q as (cos, sin) pairs: difference() on SO(2)
    ("three_link", "planar"),  # redundant: the null-space posture
    ("ur5", "position"),
    ("ur5", "pose"),
    ("panda", "position"),  # redundant
    ("panda", "pose"),  # redundant, SO(3) error
]


def _random_steps(robot, task, rng, n):
    for _ in range(n):
        q = pin.integrate(robot.model, robot.home, rng.normal(0.0, 0.3, robot.nv))
        v = rng.normal(0.0, 1.0, robot.nv)
        q_d = pin.integrate(robot.model, robot.home, rng.normal(0.0, 0.3, robot.nv))
        x_d = task.x(q_d)
        yield (
            q,
            v,
            Reference(
                q_d,
                rng.normal(0.0, 1.0, robot.nv),
                rng.normal(0.0, 1.0, robot.nv),
                x_d,
                rng.normal(0.0, 0.1, task.m),
                rng.normal(0.0, 0.1, task.m),
            ),
        )


def _spd(rng, n, scale):
    A = rng.normal(size=(n, n))
    return scale * (np.eye(n) + 0.1 * A @ A.T)


@pytest.mark.parametrize("arm, kind", CASES)
@pytest.mark.parametrize("name", sorted(compiled.COMPILED_LAWS))
def test_compiled_equals_python_step_by_step(arms, arm, kind, name, rng):
    robot = arms[arm]
    task = TaskSpace(robot, kind)
    fast = make_controller(name, robot, task, compiled=True)
    slow = make_controller(name, robot, task, compiled=False)
    assert fast.compiled and not slow.compiled
    for c in (fast, slow):
        c.reset(2e-3)
    for k, (q, v, ref) in enumerate(_random_steps(robot, task, rng, 12)):
        if k == 4:  # matrix gains set after construction, and a new period, reach the C++ body
            for gain in fast.gain_names:
                size = np.shape(getattr(fast, gain))[0]
                K = _spd(np.random.default_rng(k), size, 3.0)
                setattr(fast, gain, K)
                setattr(slow, gain, K)
            fast.dt = slow.dt = 5e-3
        u_fast = fast.compute(0.0, q, v, ref)
        u_slow = type(slow).compute(slow, 0.0, q, v, ref)
        assert u_fast.shape == u_slow.shape == (robot.nv,)
        np.testing.assert_allclose(u_fast, u_slow, rtol=0, atol=RTOL * max(1, np.abs(u_slow).max()))
        for key, value in slow.state.items():  # the integral, updated by both
            np.testing.assert_allclose(fast.state[key], value, rtol=1e-12, atol=1e-15)
    if name == "backstepping":
        assert fast.last_lyapunov == pytest.approx(slow.last_lyapunov, rel=1e-10)


def _python_only(monkeypatch):
    monkeypatch.setattr(compiled, "LAWS", None)
    monkeypatch.setattr(compiled, "UNAVAILABLE", "disabled by the test")
    monkeypatch.setattr(compiled, "_warned", True)


@pytest.mark.parametrize("name", ["report-e3", "report-e6", "report-e7", "report-e8", "report-e12"])
def test_closed_loop_runs_are_the_same(name, monkeypatch):
    scenario = preset(name).replace(duration=2.0)
    log_fast, setup = run(scenario)
    assert setup.controller.compiled
    _python_only(monkeypatch)
    log_slow, setup_slow = run(scenario)
    assert not setup_slow.controller.compiled
    scale = max(1.0, np.abs(log_slow.q).max())
    np.testing.assert_allclose(log_fast.q, log_slow.q, rtol=0, atol=1e-9 * scale)
    if log_slow.tau is not None:
        np.testing.assert_allclose(
            log_fast.tau, log_slow.tau, rtol=0, atol=1e-9 * max(1, np.abs(log_slow.tau).max())
        )


def test_gains_set_later_are_shaped_and_reach_the_compiled_body(two_link):
    c = make_controller("pd-gravity", two_link, compiled=True)
    c.reset(1e-3)
    c.kp = 10.0  # a scalar, as at construction
    c.kd = [2.0, 3.0]  # a vector
    np.testing.assert_array_equal(c.kp, 10.0 * np.eye(2))
    q, v = two_link.home, np.array([0.5, -1.0])
    ref = Reference(two_link.home + 0.1, np.zeros(2), np.zeros(2))
    tau = c.compute(0.0, q, v, ref)
    expected = 10.0 * 0.1 + np.array([2.0, 3.0]) * (0.0 - v) + two_link.gravity(q)
    np.testing.assert_allclose(tau, expected, rtol=1e-13)
    q, v = q, np.zeros(2)
    with pytest.raises(InvalidArgument, match=r"gain kd has shape \(3,\), expected a scalar"):
        c.kd = [1.0, 2.0, 3.0]
    c.kp = -1.0  # the stability analysis probes negative gains this way
    np.testing.assert_allclose(
        c.compute(0.0, q, np.zeros(2), ref), -0.1 + two_link.gravity(q), rtol=1e-13
    )


def test_integral_is_shared_with_the_python_state(two_link):
    c = make_controller("pid-gravity", two_link, ki=2.0, compiled=True)
    c.reset(0.01)
    holder = c.integral.value
    c.integral.value = [0.3, -0.7]  # set in place: the C++ body sees it
    assert c.integral.value is holder
    q, ref = two_link.home, Reference(two_link.home + 0.1, np.zeros(2), np.zeros(2))
    tau = c.compute(0.0, q, np.zeros(2), ref)
    np.testing.assert_allclose(c.state["integral"], [0.3 + 0.001, -0.7 + 0.001], rtol=1e-14)
    g = two_link.gravity(q)
    np.testing.assert_allclose(tau, 4 * 0.1 + 2.0 * c.state["integral"] + g, rtol=1e-13)
    c.reset(0.01)
    assert c.integral.value is holder and not holder.any()


def test_inputs_other_than_float_arrays_are_converted(two_link):
    c = make_controller("computed-torque", two_link, compiled=True)
    c.reset(1e-3)
    q, v = np.array([0.2, 0.4]), np.array([0.1, -0.3])
    ref = Reference(np.array([0.3, 0.1]), np.zeros(2), np.array([1.0, 2.0]))
    expected = c.compute(0.0, q, v, ref)
    strided = np.zeros((2, 2))
    strided[:, 0] = q
    as_lists = Reference([0.3, 0.1], [0, 0], [1, 2])
    np.testing.assert_array_equal(c.compute(0.0, list(q), v.tolist(), as_lists), expected)
    np.testing.assert_array_equal(c.compute(0.0, strided[:, 0], v, ref), expected)


def test_bad_inputs_raise_one_clear_error(two_link, two_link_task):
    c = make_controller("operational-space", two_link, two_link_task, compiled=True)
    q, v = two_link.home, np.zeros(2)
    with pytest.raises(InvalidArgument, match="q must have 2 entries, got 3"):
        c.compute(0.0, np.zeros(3), v, Reference(x=np.zeros(2), dx=np.zeros(2), ddx=np.zeros(2)))
    with pytest.raises(InvalidArgument, match=r"ref\.x is None"):
        c.compute(0.0, q, v, Reference(dx=np.zeros(2), ddx=np.zeros(2)))
    with pytest.raises(InvalidArgument, match=r"ref\.ddx must have 2 entries, got 6"):
        c.compute(0.0, q, v, Reference(x=np.zeros(2), dx=np.zeros(2), ddx=np.zeros(6)))
    with pytest.raises(InvalidArgument, match="ref has no field x; pass a Reference"):
        c.compute(0.0, q, v, (1, 2))


def test_compiled_true_says_why_it_cannot(two_link):
    with pytest.raises(InvalidArgument, match="anti-windup 'clamp' runs only in the Python body"):
        make_controller("pid-gravity", two_link, anti_windup="clamp", compiled=True)
    with pytest.raises(InvalidArgument, match="'feed-forward' has no compiled body"):
        make_controller("feed-forward", two_link, compiled=True)
    # anti-windup with the default runs the Python body, which has it
    assert not make_controller("pid-gravity", two_link, anti_windup="clamp").compiled


def test_a_different_pinocchio_or_the_switch_means_python(monkeypatch):
    monkeypatch.setattr(compiled.pin, "__version__", "0.0.1")
    laws, why = compiled._load()
    assert laws is None
    assert "built for Pinocchio" in why and "0.0.1 is running" in why
    assert f"pip install pin=={compiled.LAWS.PINOCCHIO_VERSION}" in why
    assert "--no-build-isolation" in why
    monkeypatch.undo()
    monkeypatch.setenv("STACK_PURE_PYTHON", "1")
    assert compiled._load() == (None, "STACK_PURE_PYTHON is set")
    monkeypatch.delenv("STACK_PURE_PYTHON")
    assert compiled._load()[0] is compiled.LAWS


def test_unavailable_body_warns_once_and_runs_python(two_link, monkeypatch):
    monkeypatch.setattr(compiled, "LAWS", None)
    monkeypatch.setattr(compiled, "UNAVAILABLE", "not built")
    monkeypatch.setattr(compiled, "_warned", False)
    with pytest.warns(UserWarning, match="control laws run in Python.*not built"):
        c = make_controller("computed-torque", two_link)
    assert not c.compiled
    with pytest.raises(InvalidArgument, match="not built"):
        make_controller("computed-torque", two_link, compiled=True)


def test_stability_probe_restores_the_shared_integral():
    # the sweep's linearisation probes the controller and restores its state; the compiled
    # body must then compute with the restored integral, as the Python body does
    from stack.sweep.stability import linearise

    setup = build(preset("report-e7").replace(duration=2.0))
    c = setup.controller
    assert c.compiled
    c.reset(0.01)
    c.integral.value = [0.5, -0.25]
    linearise(setup, samples=2)
    np.testing.assert_array_equal(c.state["integral"], [0.5, -0.25])
    twin = make_controller("pid-gravity", setup.robot, kp=c.kp, ki=c.ki, kd=c.kd, compiled=False)
    twin.reset(0.01)
    twin.integral.value = [0.5, -0.25]
    ref = setup.reference.at(3)
    np.testing.assert_allclose(
        c.compute(0.03, setup.q0, np.zeros(2), ref),
        twin.compute(0.03, setup.q0, np.zeros(2), ref),
        rtol=1e-12,
    )


def test_what_the_compiled_body_copies_cannot_be_swapped(two_link, two_link_task):
    c = make_controller("operational-space", two_link, two_link_task, compiled=True)
    for name in ("model", "task", "posture", "robot"):
        with pytest.raises(InvalidArgument, match=f"{name} is fixed once the compiled body"):
            setattr(c, name, getattr(c, name))
    python = make_controller("operational-space", two_link, two_link_task, compiled=False)
    python.posture = None  # the Python body may change anything


def test_subclasses_and_other_task_spaces_run_their_python_body(two_link, two_link_task):
    from stack.controllers import PIDGravity

    class Mine(PIDGravity):
        def compute(self, t, q, v, ref):
            return np.full(2, 123.0)

    c = Mine(two_link)
    assert not c.compiled
    assert c.compute(0.0, two_link.home, np.zeros(2), Reference(two_link.home)) == pytest.approx(
        [123.0, 123.0]
    )
    with pytest.raises(InvalidArgument, match="Mine subclasses 'pid-gravity'"):
        Mine(two_link, compiled=True)

    class MyTask(TaskSpace):
        pass

    assert not make_controller("task-pd-gravity", two_link, MyTask(two_link)).compiled


def test_copies_and_pickles_get_their_own_compiled_body(two_link):
    import copy
    import pickle

    c = make_controller("computed-torque", two_link, kp=9.0, kd=6.0, compiled=True)
    c.reset(1e-3)
    q, v = np.array([0.2, 0.4]), np.array([0.1, -0.3])
    ref = Reference(np.array([0.3, 0.1]), np.zeros(2), np.array([1.0, 2.0]))
    tau = c.compute(0.0, q, v, ref)
    for other in (copy.copy(c), copy.deepcopy(c), pickle.loads(pickle.dumps(c))):
        assert other.compiled and other._core is not c._core
        np.testing.assert_allclose(other.compute(0.0, q, v, ref), tau, rtol=1e-14)
        other.kp = 1.0  # changes the copy only
        assert not np.allclose(other.compute(0.0, q, v, ref), tau)
        np.testing.assert_array_equal(c.compute(0.0, q, v, ref), tau)


def test_inputs_the_python_body_takes_the_compiled_one_takes(two_link, two_link_task):
    from types import SimpleNamespace

    c = make_controller("kinematic-p", two_link, compiled=True)
    ref = Reference(two_link.home + 0.1, np.array([0.5, 0.0]))
    np.testing.assert_allclose(c.compute(0.0, two_link.home, None, ref), [0.9, 0.4], rtol=1e-14)
    plain = SimpleNamespace(q=ref.q, v=ref.v)  # any object with the fields
    np.testing.assert_allclose(c.compute(0.0, two_link.home, None, plain), [0.9, 0.4])


def test_reentering_compute_while_reading_inputs_is_refused(two_link):
    c = make_controller("computed-torque", two_link, compiled=True)
    zero = np.zeros(2)

    class Sneaky:
        def __array__(self, dtype=None, copy=None):
            c.compute(0.0, zero, zero, Reference(zero, zero, zero))
            return np.zeros(2)

    with pytest.raises(InvalidArgument, match="re-entered"):
        c.compute(0.0, Sneaky(), zero, Reference(zero, zero, zero))
    np.testing.assert_allclose(  # and the body is usable afterwards
        c.compute(0.0, zero, zero, Reference(zero, zero, zero)), two_link.gravity(zero)
    )


@pytest.mark.parametrize("name", ["report-e7", "report-e8", "report-e12"])
def test_linearisation_is_the_same_with_either_body(name, monkeypatch):
    from stack.sweep.stability import linearise

    scenario = preset(name).replace(duration=2.0)
    setup = build(scenario)
    assert setup.controller.compiled
    fast = linearise(setup, samples=3)
    _python_only(monkeypatch)
    slow = linearise(build(scenario), samples=3)
    for A_fast, A_slow in zip(fast.jacobians, slow.jacobians, strict=True):
        np.testing.assert_allclose(A_fast, A_slow, rtol=0, atol=1e-6 * max(1, np.abs(A_slow).max()))


def test_stability_probe_restores_the_compiled_lyapunov():
    from stack.sweep.stability import linearise

    setup = build(preset("report-e8").replace(duration=2.0))
    c = setup.controller
    assert c.compiled
    c.reset(0.01)
    c.compute(
        0.0,
        setup.q0,
        np.zeros(2),
        setup.reference.at(0)
        if hasattr(setup.reference, "at")
        else Reference(
            x=setup.reference.x[0], dx=setup.reference.dx[0], ddx=setup.reference.ddx[0]
        ),
    )
    before = c.last_lyapunov
    assert before > 1.0
    linearise(setup, samples=2)
    assert c.last_lyapunov == before
