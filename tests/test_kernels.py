"""The compiled kernels (kernels/*.cpp) against the Python bodies, which are the reference,
and how a backend is chosen (explicitly, by make_controller's ``backend``)."""

import numpy as np
import pinocchio as pin
import pytest

import stack
from stack.controllers import LAWS, Reference, kernels, make_controller
from stack.errors import InvalidArgument
from stack.presets import preset
from stack.scenario import build, run
from stack.task_space import RCOND, TaskSpace, damped_inverse_spd

# every test here compares a kernel with its Python body, so needs the kernels built; where a
# C++ compiler works they must be (tests/test_backends.py fails otherwise), so this skips only
# on an install made without one, where there is nothing to compare
pytestmark = pytest.mark.skipif(kernels.EXTENSION is None, reason=str(kernels.UNAVAILABLE))

RTOL = 1e-10  # of max(1, |command|): the two bodies differ only in rounding (seen: ≤ 6e-14)
KERNEL_LAWS = sorted(name for name, spec in LAWS.items() if spec.kernel)


def test_the_kernels_are_the_registry_s(two_link, two_link_task):
    assert kernels.EXTENSION is not None, kernels.UNAVAILABLE
    # the extension's kernels are exactly the rows that declare one, with the same gains
    assert set(kernels.EXTENSION.NAMES) == set(KERNEL_LAWS)
    for name in KERNEL_LAWS:
        assert kernels.EXTENSION.GAINS[name] == LAWS[name].gains, name
    for name, spec in LAWS.items():
        c = make_controller(name, two_link, two_link_task)  # backend "auto"
        assert c.backend == ("compiled" if spec.kernel else "python"), name
        # nothing is rebound: compute is the class's Python body; step runs the backend
        assert "compute" not in vars(c) and "step" not in vars(c)
        assert c.step == (c.kernel.compute if spec.kernel else c.compute)
        p = make_controller(name, two_link, two_link_task, backend="python")
        assert p.backend == "python" and p.kernel is None and p.step == p.compute


def test_shared_helper_has_one_formulation(rng):
    # damped_inverse_spd is written in both languages: the same numbers, damped or not
    for n in (2, 3, 6):
        A = rng.normal(size=(n, n))
        spd = A @ A.T + 0.1 * np.eye(n)
        w, V = np.linalg.eigh(spd)
        w[0] = 1e-6 * w[-1]  # below rcond·w_max: damped
        near_singular = (V * w) @ V.T
        rank_one = np.outer(A[:, 0], A[:, 0])  # singular: a stretched arm's J Jᵀ
        for M in (spd, near_singular, rank_one):
            expected = damped_inverse_spd(M, RCOND)
            got = kernels.EXTENSION.damped_inverse_spd(M, RCOND)
            scale = np.abs(expected).max()
            np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12 * scale)


@pytest.fixture(scope="module")
def arms(three_link, tmp_path_factory):
    continuous = tmp_path_factory.mktemp("urdf") / "two_link_continuous.urdf"
    shipped = stack.model.catalogue.shipped_urdf_dir() / "two_link.urdf"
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
@pytest.mark.parametrize("name", KERNEL_LAWS)
def test_compiled_equals_python_step_by_step(arms, arm, kind, name, rng):
    robot = arms[arm]
    task = TaskSpace(robot, kind)
    # (the adaptive law unprojected: its projection stops within a tolerance of the
    # consistent set, not at one point; test_consistency.py and test_adaptive.py compare it)
    opts = {"projection": "none"} if name == "adaptive-computed-torque" else {}
    fast = make_controller(name, robot, task, backend="compiled", **opts)
    slow = make_controller(name, robot, task, backend="python", **opts)
    assert fast.backend == "compiled" and slow.backend == "python"
    for c in (fast, slow):
        c.reset(2e-3)
    for k, (q, v, ref) in enumerate(_random_steps(robot, task, rng, 12)):
        if k == 4:  # matrix gains set after construction reach the kernel
            gains = {g: _spd(np.random.default_rng(k), fast.gain_size(g), 3.0)
                     for g in fast.gain_names}
            for c in (fast, slow):
                c.set_gains(**gains)
        if k == 8:  # and so does a new period (the state carries on: set it as it was)
            for c in (fast, slow):
                kept = {key: value.copy() for key, value in c.state.items()}
                c.reset(5e-3)
                if "integral" in kept:
                    c.integral.value = kept["integral"]
                if "theta" in kept:  # the adaptive law's estimate, shared in place too
                    c.theta = kept["theta"]
        u_fast = fast.step(0.0, q, v, ref)
        u_slow = slow.compute(0.0, q, v, ref)
        assert u_fast.shape == u_slow.shape == (robot.nv,)
        np.testing.assert_allclose(u_fast, u_slow, rtol=0, atol=RTOL * max(1, np.abs(u_slow).max()))
        for key, value in slow.state.items():  # the integral, updated by both
            np.testing.assert_allclose(fast.state[key], value, rtol=1e-12, atol=1e-15)
    if name == "backstepping":
        assert fast.last_lyapunov == pytest.approx(slow.last_lyapunov, rel=1e-10)


@pytest.mark.parametrize("arm, kind", [("three_link", "planar"), ("panda", "position")])
@pytest.mark.parametrize("name", ["operational-space", "task-pd-gravity", "task-pid-gravity"])
def test_the_reference_posture_is_the_python_body_s(arms, arm, kind, name, rng):
    # a redundant arm's posture following the reference's joints (q_ref, v_ref), an unknown
    # arm's default: the kernel runs it (POSTURE_TARGETS) and matches the Python body
    robot = arms[arm]
    task = TaskSpace(robot, kind)
    assert task.m < robot.nv and "reference" in kernels.EXTENSION.POSTURE_TARGETS
    fast = make_controller(name, robot, task, backend="compiled", posture_target="reference")
    slow = make_controller(name, robot, task, backend="python", posture_target="reference")
    home = make_controller(name, robot, task, backend="python")
    assert fast.backend == "compiled" and fast.posture.target == "reference"
    for c in (fast, slow, home):
        c.reset(2e-3)
    moved = 0.0
    for q, v, ref in _random_steps(robot, task, rng, 8):
        u_fast = fast.step(0.0, q, v, ref)
        u_slow = slow.compute(0.0, q, v, ref)
        np.testing.assert_allclose(u_fast, u_slow, rtol=0, atol=RTOL * max(1, np.abs(u_slow).max()))
        moved = max(moved, np.abs(u_slow - home.compute(0.0, q, v, ref)).max())
    assert moved > 1e-3  # the target matters: towards q_home the torques differ


@pytest.mark.parametrize("name", ["report-e3", "report-e6", "report-e7", "report-e8", "report-e12"])
def test_closed_loop_runs_are_the_same(name):
    scenario = preset(name).replace(duration=2.0)
    log_fast, setup = run(scenario.replace(backend="compiled"))
    assert setup.controller.backend == "compiled"
    assert setup.settings["backend"] == "compiled"
    log_slow, setup_slow = run(scenario.replace(backend="python"))
    assert setup_slow.controller.backend == setup_slow.settings["backend"] == "python"
    scale = max(1.0, np.abs(log_slow.q).max())
    np.testing.assert_allclose(log_fast.q, log_slow.q, rtol=0, atol=1e-9 * scale)
    if log_slow.tau is not None:
        np.testing.assert_allclose(
            log_fast.tau, log_slow.tau, rtol=0, atol=1e-9 * max(1, np.abs(log_slow.tau).max())
        )


def test_integral_is_shared_with_the_python_state(two_link):
    c = make_controller("pid-gravity", two_link, ki=2.0, backend="compiled")
    c.reset(0.01)
    holder = c.integral.value
    c.integral.value = [0.3, -0.7]  # set in place: the C++ body sees it
    assert c.integral.value is holder
    q, ref = two_link.home, Reference(two_link.home + 0.1, np.zeros(2), np.zeros(2))
    tau = c.step(0.0, q, np.zeros(2), ref)
    np.testing.assert_allclose(c.state["integral"], [0.3 + 0.001, -0.7 + 0.001], rtol=1e-14)
    g = two_link.gravity(q)
    np.testing.assert_allclose(tau, 4 * 0.1 + 2.0 * c.state["integral"] + g, rtol=1e-13)
    c.reset(0.01)
    assert c.integral.value is holder and not holder.any()


def test_inputs_other_than_float_arrays_are_converted(two_link):
    c = make_controller("computed-torque", two_link, backend="compiled")
    c.reset(1e-3)
    q, v = np.array([0.2, 0.4]), np.array([0.1, -0.3])
    ref = Reference(np.array([0.3, 0.1]), np.zeros(2), np.array([1.0, 2.0]))
    expected = c.step(0.0, q, v, ref)
    strided = np.zeros((2, 2))
    strided[:, 0] = q
    as_lists = Reference([0.3, 0.1], [0, 0], [1, 2])
    np.testing.assert_array_equal(c.step(0.0, list(q), v.tolist(), as_lists), expected)
    np.testing.assert_array_equal(c.step(0.0, strided[:, 0], v, ref), expected)


def test_bad_inputs_raise_one_clear_error(two_link, two_link_task):
    c = make_controller("operational-space", two_link, two_link_task, backend="compiled")
    q, v = two_link.home, np.zeros(2)
    with pytest.raises(InvalidArgument, match="q must have 2 entries, got 3"):
        c.step(0.0, np.zeros(3), v, Reference(x=np.zeros(2), dx=np.zeros(2), ddx=np.zeros(2)))
    with pytest.raises(InvalidArgument, match=r"ref\.x is None"):
        c.step(0.0, q, v, Reference(dx=np.zeros(2), ddx=np.zeros(2)))
    with pytest.raises(InvalidArgument, match=r"ref\.ddx must have 2 entries, got 6"):
        c.step(0.0, q, v, Reference(x=np.zeros(2), dx=np.zeros(2), ddx=np.zeros(6)))
    with pytest.raises(InvalidArgument, match="ref has no field x; pass a Reference"):
        c.step(0.0, q, v, (1, 2))
    with pytest.raises(InvalidArgument, match="law operational-space has no gain ki; its gains: "
                                              "kp, kd"):
        c.kernel.set_gain("ki", np.eye(2))


def test_a_different_pinocchio_or_the_switch_means_python(monkeypatch):
    monkeypatch.setattr(kernels.pin, "__version__", "0.0.1")
    extension, why = kernels._load()
    assert extension is None
    assert "built for Pinocchio" in why and "0.0.1 is running" in why
    assert f"pip install pin=={kernels.EXTENSION.PINOCCHIO_VERSION}" in why
    assert "--no-build-isolation" in why
    monkeypatch.undo()
    monkeypatch.setenv("STACK_PURE_PYTHON", "1")
    assert kernels._load() == (None, "STACK_PURE_PYTHON is set")
    monkeypatch.delenv("STACK_PURE_PYTHON")
    assert kernels._load()[0] is kernels.EXTENSION


def test_stability_probe_restores_the_shared_integral():
    # the sweep's linearisation probes the controller and restores its state; the kernel
    # must then compute with the restored integral and period, as the Python body does
    from stack.sweep.stability import linearise

    setup = build(preset("report-e7").replace(duration=2.0))
    c = setup.controller
    assert c.backend == "compiled"
    c.reset(0.01)
    c.integral.value = [0.5, -0.25]
    linearise(setup, samples=2)
    np.testing.assert_array_equal(c.state["integral"], [0.5, -0.25])
    assert c.dt == 0.01
    twin = make_controller("pid-gravity", setup.robot, kp=c.kp, ki=c.ki, kd=c.kd,
                           backend="python")
    twin.reset(0.01)
    twin.integral.value = [0.5, -0.25]
    ref = setup.reference.at(3)
    np.testing.assert_allclose(
        c.step(0.03, setup.q0, np.zeros(2), ref),
        twin.step(0.03, setup.q0, np.zeros(2), ref),
        rtol=1e-12,
    )


def test_inputs_the_python_body_takes_the_kernel_takes(two_link, two_link_task):
    from types import SimpleNamespace

    c = make_controller("kinematic-p", two_link, backend="compiled")
    ref = Reference(two_link.home + 0.1, np.array([0.5, 0.0]))
    np.testing.assert_allclose(c.step(0.0, two_link.home, None, ref), [0.9, 0.4], rtol=1e-14)
    plain = SimpleNamespace(q=ref.q, v=ref.v)  # any object with the fields
    np.testing.assert_allclose(c.step(0.0, two_link.home, None, plain), [0.9, 0.4])
    np.testing.assert_allclose(c.compute(0.0, two_link.home, None, plain), [0.9, 0.4])


def test_reentering_the_kernel_while_reading_inputs_is_refused(two_link):
    c = make_controller("computed-torque", two_link, backend="compiled")
    zero = np.zeros(2)

    class Sneaky:
        def __array__(self, dtype=None, copy=None):
            c.step(0.0, zero, zero, Reference(zero, zero, zero))
            return np.zeros(2)

    with pytest.raises(InvalidArgument, match="re-entered"):
        c.step(0.0, Sneaky(), zero, Reference(zero, zero, zero))
    np.testing.assert_allclose(  # and the kernel is usable afterwards
        c.step(0.0, zero, zero, Reference(zero, zero, zero)), two_link.gravity(zero)
    )


@pytest.mark.parametrize("name", ["report-e7", "report-e8", "report-e12"])
def test_linearisation_is_the_same_on_either_backend(name):
    from stack.sweep.stability import linearise

    scenario = preset(name).replace(duration=2.0)
    setup = build(scenario)
    assert setup.controller.backend == "compiled"
    fast = linearise(setup, samples=3)
    slow = linearise(build(scenario.replace(backend="python")), samples=3)
    for A_fast, A_slow in zip(fast.jacobians, slow.jacobians, strict=True):
        np.testing.assert_allclose(A_fast, A_slow, rtol=0, atol=1e-6 * max(1, np.abs(A_slow).max()))


def test_stability_probe_restores_the_kernel_s_lyapunov():
    from stack.sweep.stability import linearise

    setup = build(preset("report-e8").replace(duration=2.0))
    c = setup.controller
    assert c.backend == "compiled"
    c.reset(0.01)
    c.step(0.0, setup.q0, np.zeros(2), setup.reference.at(0))
    before = c.last_lyapunov
    assert before > 1.0
    linearise(setup, samples=2)
    assert c.last_lyapunov == before


@pytest.mark.parametrize("arm", ["two_link_continuous", "ur5", "panda"])
def test_the_mpc_filter_kernel_is_its_python_body(arms, arm, rng):
    # the mpc law's limit filter (LimitFilter.filter, a part with a kernel: PARTS): the same
    # torque and the same record (status, iterations, active) as its Python body, on commands
    # it returns as they are, ones its QP cuts and ones whose limits conflict (relaxed)
    from stack.controllers.mpc.filter import LimitFilter
    from stack.model.limits import JointLimits

    robot = arms[arm]
    assert "mpc-filter" in kernels.EXTENSION.PARTS
    assert "mpc-filter" not in kernels.EXTENSION.NAMES  # (not a registry law)
    limits = JointLimits.of(robot, scale=0.3)
    fast, slow = LimitFilter(robot, limits), LimitFilter(robot, limits)
    slow.kernel = None
    assert fast.backend == "compiled" and slow.backend == "python"
    for f in (fast, slow):
        f.reset(2e-3)
    model, data = robot.model, robot.model.createData()
    for k in range(60):
        q = pin.integrate(model, robot.home, rng.normal(0.0, 0.3, robot.nv))
        v = rng.uniform(-1.1, 1.1, robot.nv) * limits.v_max
        n = pin.nonLinearEffects(model, data, q, v)
        spread = (0.0, 0.5, 5.0)[k % 3]  # the gravity torque; near it; far beyond the box
        u = n + rng.uniform(-1, 1, robot.nv) * spread * limits.tau_max
        tau_fast = fast.filter(0.0, q, v, u)
        tau_slow = slow.filter(0.0, q, v, u)
        np.testing.assert_allclose(tau_fast, tau_slow, rtol=0,
                                   atol=RTOL * max(1, np.abs(tau_slow).max()))
    record_fast, record_slow = fast.diagnostics(), slow.diagnostics()
    np.testing.assert_array_equal(record_fast["qp_status"], record_slow["qp_status"])
    # ProxQP stops at a tolerance, and counts a multiplier above ACTIVE_TOL as active: its H
    # and g rounded apart (1e-16) can move the stop (by one iteration mostly, 26 once on an
    # ill-conditioned QP, the torque the same to 1e-10) and a multiplier at the threshold
    # across it; at most a tenth of the steps
    for key in ("qp_iterations", "qp_active"):
        apart = record_fast[key].astype(int) - record_slow[key]
        assert np.count_nonzero(apart) <= 6, (key, apart)
    statuses = set(record_slow["qp_status"].tolist())
    assert {0, 1} <= statuses, statuses  # both the shortcut and the QP were compared


def test_the_mpc_law_s_compiled_parts_follow_the_backend_asked_for(arms):
    # the mpc law has no kernel of its own (its backend is python); its compiled solve and
    # its filter's kernel run on "auto" and are dropped on "python"
    assert kernels.mpc_step_unavailable() is None, kernels.mpc_step_unavailable()
    robot, task = arms["panda"], TaskSpace(arms["panda"], "position")
    auto = make_controller("mpc", robot, task)
    python = make_controller("mpc", robot, task, backend="python")
    assert auto.backend == python.backend == "python"
    assert auto.compiled_parts == ("solve", "filter") and auto.filter.backend == "compiled"
    assert python.compiled_parts == () and python.filter.kernel is None
    assert python.step_kernel is None
    assert "; compiled: solve, filter)" in repr(auto) and "compiled" not in repr(python)


# the mpc law's cases: task space with both solvers, at 1 kHz too (a fractional shift of the
# plan), joint space on the report's arm, a pose task, the feedback between solves, and an
# arm with continuous joints (nq ≠ nv: the shift interpolates on the configuration space)
MPC_CASES = [
    ("mpc-panda-circle", {}),
    ("mpc-panda-circle", {"mpc_solver": "fddp", "dt": 0.001}),
    ("mpc-e6", {"duration": 0.6}),
    ("mpc-ur5-reach", {"task": "pose"}),
    ("mpc-panda-circle", {"mpc_solver": "fddp", "mpc_every": 5}),
    # CSQP with the sphere's distance constraints (the problem rebuilt at the first solve,
    # its Python residual called back from the compiled solve) and the filter's rows
    ("obstacle-panda-circle", {"controller": "mpc", "mpc_solver": "csqp"}),
]


@pytest.mark.parametrize("name, options", MPC_CASES)
def test_the_mpc_law_s_compiled_run_is_its_python_body_s(name, options):
    scenario = preset(name).replace(**{"duration": 0.3, **options})
    log_fast, setup_fast = run(scenario.replace(backend="auto"))
    log_slow, setup_slow = run(scenario.replace(backend="python"))
    fast, slow = setup_fast.controller, setup_slow.controller
    rows = fast.collision is not None  # the filter's QP with collision rows
    assert fast.compiled_parts == ("solve", "filter")
    assert slow.compiled_parts == ()
    assert (fast.constrained or None) == (slow.constrained or None)
    assert not rows or fast.constrained  # (the plan's distance constraints are compared too)
    assert len(log_fast.t) == len(log_slow.t) > 25
    np.testing.assert_allclose(log_fast.q, log_slow.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(log_fast.tau, log_slow.tau, rtol=0,
                               atol=1e-9 * max(1, np.abs(log_slow.tau).max()))
    for key in ("mpc_iterations", "mpc_cost", "mpc_stop", "mpc_violation", "mpc_step_length"):
        a, b = log_fast.diagnostics[key], log_slow.diagnostics[key]
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-9, err_msg=key)
    # the filter passes a command through or solves its QP: a command on a torque bound to
    # rounding (Box-FDDP's, clamped) is either, with the same torque
    status = log_fast.diagnostics["mpc_filter_status"] != log_slow.diagnostics["mpc_filter_status"]
    assert status.mean() <= 0.1, status.mean()
    # the plan held and the last solve's guess, read from the kernel, are the Python body's
    for got, want in zip(fast.plan(), slow.plan()):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    for got, want in zip(fast.last_guess()[:2], slow.last_guess()[:2]):
        np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1e-9)


@pytest.mark.parametrize("arm, space, every", [("two_link_continuous", "joint", 1),
                                               ("two_link_continuous", "joint", 3),
                                               ("three_link", "task", 1)])
@pytest.mark.parametrize("ahead", ["preview", "follow"])
def test_the_mpc_law_s_compiled_steps_are_its_python_body_s(arms, arm, space, every, ahead, rng):
    # the same states to both laws, step by step: an arm with continuous joints (nq ≠ nv:
    # the warm start interpolates q on the configuration space, the preview normalises it),
    # the plan's feedback between solves, a planar task (the out-of-plane row from the frame),
    # and the reference read ahead from sampled rows (set_preview) or a live one (follow)
    from stack.reference import Reference, ReferenceArrays

    robot = arms[arm]
    task = TaskSpace(robot, "planar") if space == "task" else None
    steps, dt = 40, 0.002
    t = dt * np.arange(steps)
    q = np.array([pin.integrate(robot.model, robot.home, 0.3 * np.sin(3 * s + np.arange(robot.nv)))
                  for s in t])
    v = np.array([0.9 * np.cos(3 * s + np.arange(robot.nv)) for s in t])
    x = None if task is None else np.array([task.x(qk) for qk in q])
    rows = ReferenceArrays(q, v, np.zeros_like(v), x, None if x is None else np.zeros_like(x),
                           None if x is None else np.zeros_like(x))

    def reference_at(s):
        k = min(int(round(s / dt)), steps - 1)
        return Reference(q[k], v[k], np.zeros(robot.nv), None if x is None else x[k],
                         None if x is None else np.zeros(task.m),
                         None if x is None else np.zeros(task.m))

    laws = [make_controller("mpc", robot, task, space=space, horizon=8, knot_dt=0.005,
                            every=every, backend=backend) for backend in ("auto", "python")]
    assert laws[0].compiled_parts and not laws[1].compiled_parts
    for law in laws:
        law.reset(dt)
        law.set_preview(t, rows) if ahead == "preview" else law.follow(reference_at)
    for k in range(steps):
        qk = pin.integrate(robot.model, q[k], rng.normal(0.0, 0.01, robot.nv))
        vk = v[k] + rng.normal(0.0, 0.05, robot.nv)
        u_fast, u_slow = (law.compute(t[k], qk, vk, rows.at(k)) for law in laws)
        np.testing.assert_allclose(u_fast, u_slow, rtol=0,
                                   atol=1e-9 * max(1, np.abs(u_slow).max()))
    for got, want in zip(laws[0].plan(), laws[1].plan()):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


# the collision rows' cases: the report's arm (fewer pairs than the broad phase's threshold:
# every pair computed), the Panda's self-collision and three obstacle types through the
# broad phase, and its meshes (coal's normal unset: the one from the witness points)
ROWS_CASES = [
    ("two_link", ["sphere:0.7,0,0.4,0.05", "box:0.2,0,0.7,0.1,0.2,0.05,0.3,0.2,0.1",
                  "capsule:0.6,0,-0.3,0.03,0.2,1.0,0.4,0"], True, 1.0, 40),
    ("panda", ["sphere:0.4,0,0.5,0.05", "box:0.3,0.2,0.3,0.1,0.2,0.05,0.3,0.2,0.1",
               "capsule:0.3,-0.2,0.5,0.03,0.2,1.0,0,0"], True, 0.4, 40),
    ("panda", ["sphere:0.4,0,0.5,0.05"], False, 0.4, 6),
]


@pytest.mark.parametrize("arm, obstacles, hulls, spread, states", ROWS_CASES)
def test_the_collision_rows_kernel_is_its_python_body(arm, obstacles, hulls, spread, states,
                                                      rng):
    # Collision.rows in one C++ call (kernels/collision.cpp) against its Python body: the
    # same pairs, d, n, J_d, and with v, ḋ and J̇_d v; at the influence distance of the
    # rows and at inf (every pair), at states in and out of contact
    from stack.collision.distance import Collision
    from stack.collision.obstacles import obstacles_of
    from stack.model.robot import load_robot

    robot = load_robot(arm)
    fast = Collision(robot, obstacles_of(obstacles), hulls=hulls)
    slow = fast.copy()
    slow.kernel = None
    assert fast.kernel is not None
    found, penetrating = 0, 0
    for _ in range(states):
        q = pin.integrate(robot.model, robot.home, rng.normal(0.0, spread, robot.nv))
        v = rng.normal(0.0, 1.0, robot.nv)
        for influence in (0.1, np.inf):
            for velocity in (None, v):
                got = fast.rows(q, influence, velocity)
                want = slow.rows(q, influence, velocity)
                np.testing.assert_array_equal(got.index, want.index)
                for key in ("d", "n", "J", "d_dot", "drift"):
                    a, b = getattr(got, key), getattr(want, key)
                    if b is None:
                        assert a is None, key
                        continue
                    assert a.shape == b.shape, key
                    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, err_msg=key)
                # what the rows leave behind for the witnesses (Avoidance.drift reads them)
                if len(want.index):
                    for x, y in zip(fast.witnesses(got.index), slow.witnesses(want.index)):
                        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
                found += len(want.index) if influence == 0.1 else 0
                penetrating += int(np.count_nonzero(want.d < 0))
    assert found >= states // 2, found  # rows were compared, not only empty sets
    assert penetrating > 0 or not hulls  # and penetrating pairs (EPA's normals) among them


def test_the_qp_laws_collision_rows_follow_the_backend_asked_for():
    # qp-resolved-rate with collision rows runs its step in Python (its backend), the rows
    # compiled on "auto" ("compiled: collision rows" in its name) and in Python on "python";
    # along the states of obstacle-panda-circle past the sphere (the Python run's, replayed
    # into both) the rows are the same to 1e-12 at every step
    from stack.scenario import law_inputs

    scenario = preset("obstacle-panda-circle").replace(controller="qp-resolved-rate",
                                                       duration=4.0)
    fast = build(scenario.replace(backend="auto")).controller
    slow = build(scenario.replace(backend="python")).controller
    assert fast.backend == slow.backend == "python"
    assert fast.compiled_parts == ("collision rows",) and slow.compiled_parts == ()
    assert "; compiled: collision rows)" in repr(fast) and "compiled" not in repr(slow)
    got, want = [], []
    for law, seen in ((fast, got), (slow, want)):
        law.reset(scenario.dt)
        collision, body = law.avoidance.collision, law.avoidance.collision.rows

        def recording(q, influence, v=None, body=body, out=seen):
            rows = body(q, influence, v)
            out.append(rows)
            return rows

        collision.rows = recording
    for t, q, v, ref in law_inputs(scenario):
        for law in (fast, slow):
            law.compute(t, q, v, ref)
    assert len(got) == len(want) > 300
    assert sum(len(r.index) for r in want) > 200  # (the steps past the sphere had rows)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a.index, b.index)
        for key in ("d", "n", "J"):
            np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=0, atol=1e-12)
        assert a.d_dot is b.d_dot is None  # (the velocity damper's rows take no rates)


# the torque QP laws with collision rows on their kernels: the Panda past the sphere (self
# pairs and the sphere's through the broad phase) in task and joint space, the report's arm
# past its disc (every pair computed), and the Panda with ProxQP held to a few iterations, so
# that collision-row QPs fail and the relaxed QP (with the rows' slack), the torque box and
# the clipped minimiser run
ROW_LAW_CASES = [
    ("obstacle-panda-circle", "qp-inverse-dynamics", {}, None),
    ("obstacle-panda-circle", "qp-computed-torque", {}, None),
    ("obstacle-2dof", "qp-inverse-dynamics", {}, None),
    # torques at 0.25× and ProxQP held to 3 iterations: the rows' QP has no feasible point on
    # some steps, and its relaxed QP, the torque box and the clipped minimiser all run
    ("obstacle-panda-circle", "qp-inverse-dynamics", {"duration": 6.0, "limit_scale": 0.25}, 3),
    ("obstacle-panda-circle", "qp-computed-torque", {"duration": 6.0, "limit_scale": 0.25}, 3),
]


@pytest.mark.parametrize("name, law, options, max_iter", ROW_LAW_CASES)
def test_the_torque_qp_laws_kernels_keep_the_collision_rows_as_their_python_body(
        name, law, options, max_iter, monkeypatch):
    # the whole step compiled (kernels/qp_laws.cpp with kernels/collision.cpp's rows), fed the
    # states of the Python body's own closed-loop run: the same rows at every step, the same
    # statuses and active rows, and torques to 1e-9. The rows' QP is solved by the active-set
    # method, quadprog in Python and eiquadprog compiled (stack.controllers.active_set): two
    # implementations that count their iterations apart (ProxQP's iterations are equal).
    # qp-inverse-dynamics on the Panda: its posture's curvature (ε = 1e-6 tr(JᵀJ)) scales the
    # solvers' rounding by up to 1/ε along the self-motion, so 1e-9 on 99 % of the steps and
    # 1e-7 on all (measured: 2 steps of 1401 above 1e-9, at most 3.1e-9); with ProxQP held to
    # 3 iterations, a relaxed QP at the edge of its iteration limit can solve in one body and
    # fail in the other (0 or 1 step of 601, measured), so statuses on 99 % of the steps, and
    # ProxQP's warm starts then differ: its iterations equal on 98 % (measured: 1 of 142 apart)
    from stack.controllers import dense_qp
    from stack.scenario import simulate_setup

    if max_iter is not None:
        monkeypatch.setattr(dense_qp, "MAX_ITER", max_iter)  # (read at each kernel build)
    scenario = preset(name).replace(controller=law, **options)
    setup = build(scenario.replace(backend="python"))
    slow = setup.controller
    fast = build(scenario.replace(backend="auto")).controller
    assert fast.backend == "compiled" and slow.backend == "python"
    assert fast.compiled_parts == slow.compiled_parts == ()
    assert "compiled" not in repr(fast)
    seen, body = [], slow.compute

    def recording(t, q, v, ref):
        tau = body(t, q, v, ref)
        seen.append((t, q.copy(), v.copy(), ref, tau.copy()))
        return tau

    slow.compute = recording
    simulate_setup(setup)
    fast.reset(scenario.dt)
    apart = np.array([np.abs(fast.step(t, q, v, ref) - tau).max() for t, q, v, ref, tau in seen])
    counts = slow.row_counts()
    np.testing.assert_array_equal(fast.row_counts(), counts)
    assert len(counts) == len(seen) and np.count_nonzero(counts) > 50
    got, want = fast.diagnostics(), slow.diagnostics()
    statuses = set(want["qp_status"].tolist())
    assert ({0, 1, 2, 3, 4} <= statuses if max_iter is not None else {0, 1} <= statuses), \
        statuses
    active_set = (want["qp_status"] == 1) & (counts > 0)  # (the others: no solver, or ProxQP)
    assert np.count_nonzero(active_set) > 50
    same = got["qp_status"] == want["qp_status"]
    proxqp = same & ~active_set
    iterations_equal = got["qp_iterations"][proxqp] == want["qp_iterations"][proxqp]
    if law == "qp-computed-torque" or name == "obstacle-2dof":
        for key in ("qp_status", "qp_active"):
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)
        assert iterations_equal.all()
        assert apart.max() <= 1e-9, apart.max()
    else:  # (after a step one body solved and the other relaxed, ProxQP's warm starts differ)
        assert np.mean(same) >= 0.99 and np.mean(apart <= 1e-9) >= 0.99
        assert np.mean(iterations_equal) >= 0.98
        if max_iter is None:  # (ProxQP held to 3 iterations: a solve at its edge goes apart)
            assert same.all() and apart.max() <= 1e-7, apart.max()
    summary = fast.diagnostics_summary()["collision_rows"]
    assert summary == slow.diagnostics_summary()["collision_rows"]
    assert summary["steps_with_rows"] == np.count_nonzero(counts)
