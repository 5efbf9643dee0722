"""Tests of stack.trajectories: exact derivatives, boundary conditions, the report's references."""

import numpy as np
import pytest

from stack.errors import InvalidArgument
from stack.trajectories import (
    Circle,
    Cubic,
    Line,
    MinimumJerk,
    Quintic,
    Sine,
    Trajectory,
    ViaPoints,
    report_circle,
    report_joint_sine,
)

SQRT2 = np.sqrt(2.0)
VIA_TIMES = np.array([0.5, 1.0, 2.5, 3.0, 4.2])  # [s]
VIA_POINTS = np.array([[0, 0], [1, -1], [0.5, 2], [2, 2], [1, 0]], dtype=float)

# name -> (factory, interval [s] on which the trajectory moves)
TRAJECTORIES = {
    "cubic": (
        lambda: Cubic([0.1, -0.4, 2.0], [0.5, 0.0, -1.0], [1.2, 0.3, -0.5], [0, 0.2, 0.4], 2.5),
        (0.0, 2.5),
    ),
    "quintic": (
        lambda: Quintic(
            [0.3, -1.0], [1.0, 0.0], [0.0, -2.0], [-0.2, 0.8], [0.5, 0.1], [1.0, 0.3], 1.7
        ),
        (0.0, 1.7),
    ),
    "minimum_jerk": (lambda: MinimumJerk([0.2, -1.0], [1.5, 0.5], 3.0), (0.0, 3.0)),
    "via_points": (
        lambda: ViaPoints(VIA_TIMES, VIA_POINTS, v0=[0.3, -0.2], vf=[0.0, 0.1]),
        (0.5, 4.2),
    ),
    "sine": (
        lambda: Sine([0.1, -0.2, 0.3], [1.0, 0.5, -2.0], [0.7, -1.3, 2.0], [0.2, 1.0, -0.5]),
        (0.0, 20.0),
    ),
    "report_joint_sine": (report_joint_sine, (0.0, 30.0)),
    "circle": (
        lambda: Circle(
            [0.1, 0.2, 0.3],
            0.25,
            -0.8,
            axis_u=[1 / SQRT2, 1 / SQRT2, 0],
            axis_w=[-0.5, 0.5, SQRT2 / 2],
            phase=0.4,
        ),
        (0.0, 20.0),
    ),
    "report_circle": (report_circle, (0.0, 30.0)),
    "line": (lambda: Line([0.1, 0.2, 0.3], [0.5, -0.1, 0.9], 1.5), (0.0, 1.5)),
}
FINITE = [
    name
    for name in TRAJECTORIES
    if name not in ("sine", "report_joint_sine", "circle", "report_circle")
]


@pytest.fixture(params=list(TRAJECTORIES))
def any_trajectory(request) -> tuple[Trajectory, tuple[float, float]]:
    factory, interval = TRAJECTORIES[request.param]
    return factory(), interval


@pytest.fixture(params=FINITE)
def finite_trajectory(request) -> tuple[Trajectory, tuple[float, float]]:
    factory, interval = TRAJECTORIES[request.param]
    return factory(), interval


def assert_sample(sample, value, derivative, second_derivative, atol):
    np.testing.assert_allclose(sample.value, value, rtol=0, atol=atol)
    np.testing.assert_allclose(sample.derivative, derivative, rtol=0, atol=atol)
    np.testing.assert_allclose(sample.second_derivative, second_derivative, rtol=0, atol=atol)


# --- properties every trajectory has -------------------------------------------------------------


def test_derivatives_match_central_finite_differences(any_trajectory):
    trajectory, (start, end) = any_trajectory
    h = 1e-5
    t = np.random.default_rng(0).uniform(start + 1e-3, end - 1e-3, 50)
    sample, plus, minus = (trajectory.sample_many(t + dt) for dt in (0.0, h, -h))
    np.testing.assert_allclose(
        sample.derivative, (plus.value - minus.value) / (2 * h), rtol=1e-6, atol=1e-6
    )
    # Differencing the derivative, not the value twice: the latter's rounding error ~ eps / h^2.
    np.testing.assert_allclose(
        sample.second_derivative,
        (plus.derivative - minus.derivative) / (2 * h),
        rtol=1e-6,
        atol=1e-6,
    )


def test_sample_many_equals_a_loop_of_sample(any_trajectory):
    trajectory, (start, end) = any_trajectory
    t = np.concatenate(
        [
            [-1.0, 0.0, start, end, end + 2.0],
            np.random.default_rng(1).uniform(start - 1.0, end + 1.0, 30),
        ]
    )
    many = trajectory.sample_many(t)
    for field in many:
        assert field.shape == (t.size, trajectory.dim)
    for i, ti in enumerate(t):
        one = trajectory.sample(ti)
        for field_one, field_many in zip(one, many, strict=True):
            assert field_one.shape == (trajectory.dim,)
            np.testing.assert_allclose(field_one, field_many[i], rtol=0, atol=1e-15)


def test_finite_trajectories_hold_their_end_values_at_rest(finite_trajectory):
    trajectory, (start, end) = finite_trajectory
    assert trajectory.duration == end
    first, last = trajectory.sample(start).value, trajectory.sample(end).value
    zero = np.zeros((3, trajectory.dim))
    before = trajectory.sample_many(np.array([-5.0, -1e-9, start - 0.1]))
    after = trajectory.sample_many(np.array([end + 1e-9, end + 0.1, end + 100.0]))
    assert_sample(before, np.tile(first, (3, 1)), zero, zero, atol=0)
    assert_sample(after, np.tile(last, (3, 1)), zero, zero, atol=0)


def test_repr_names_class_dimension_and_time_scale():
    assert repr(Cubic([0, 0], [0, 0], [1, 1], [0, 0], 8.0)) == "Cubic(dim=2, tf=8.0 s)"
    assert repr(Line([0, 0, 0], [1, 0, 0], 2)) == "Line(dim=3, tf=2.0 s)"
    assert repr(ViaPoints([0, 1, 2], [[0], [1], [0]])) == "ViaPoints(dim=1, knots=3, tf=2.0 s)"
    assert repr(report_circle()) == "Circle(dim=2, radius=0.3 m, omega=0.2 rad/s)"
    assert repr(report_joint_sine()) == "Sine(dim=2, omega=[0.2, 0.5] rad/s)"


# --- polynomials ----------------------------------------------------------------------------------


def ik_2r_unit(x: float, y: float) -> np.ndarray:
    """The report's IK2R for a1 = a2 = 1 (elbow with sin(theta2) >= 0) [rad]."""
    c2 = (x**2 + y**2 - 2.0) / 2.0
    s2 = np.sqrt(1.0 - c2**2)
    return np.array([np.arctan2(y, x) - np.arctan2(s2, 1.0 + c2), np.arctan2(s2, c2)])


@pytest.mark.parametrize(("v0", "vf"), [([0.0, 0.0], [0.0, 0.0]), ([0.3, -0.1], [-0.2, 0.4])])
def test_cubic_reproduces_the_report_cubic_tr(v0, vf):
    q0, qf, tf = ik_2r_unit(1.0, 1.0), ik_2r_unit(-1.0, 1.5), 8.0
    trajectory = Cubic(q0, v0, qf, vf, tf)
    a = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [1, tf, tf**2, tf**3], [0, 1, 2 * tf, 3 * tf**2]])
    tc = np.linalg.solve(a, np.array([q0, v0, qf, vf]))
    np.testing.assert_allclose(trajectory.coefficients, tc, rtol=0, atol=1e-12)
    t = np.linspace(0.0, tf, 81)
    powers = np.stack([np.ones_like(t), t, t**2, t**3], axis=1)
    d_powers = np.stack([np.zeros_like(t), np.ones_like(t), 2 * t, 3 * t**2], axis=1)
    sample = trajectory.sample_many(t)
    np.testing.assert_allclose(sample.value, powers @ tc, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sample.derivative, d_powers @ tc, rtol=0, atol=1e-12)


def test_cubic_boundary_conditions():
    q0, v0, qf, vf, tf = [0.1, -0.4, 2.0], [0.5, 0.0, -1.0], [1.2, 0.3, -0.5], [0, 0.2, 0.4], 2.5
    trajectory = Cubic(q0, v0, qf, vf, tf)
    for t, q, v in ((0.0, q0, v0), (tf, qf, vf)):
        sample = trajectory.sample(t)
        np.testing.assert_allclose(sample.value, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sample.derivative, v, rtol=0, atol=1e-12)


def test_quintic_boundary_conditions():
    q0, v0, a0 = [0.3, -1.0], [1.0, 0.0], [0.0, -2.0]
    qf, vf, af = [-0.2, 0.8], [0.5, 0.1], [1.0, 0.3]
    trajectory = Quintic(q0, v0, a0, qf, vf, af, 1.7)
    assert_sample(trajectory.sample(0.0), q0, v0, a0, atol=1e-12)
    assert_sample(trajectory.sample(1.7), qf, vf, af, atol=1e-12)


def test_minimum_jerk_equals_its_closed_form():
    q0, qf, tf = np.array([0.2, -1.0]), np.array([1.5, 0.5]), 3.0
    trajectory = MinimumJerk(q0, qf, tf)
    t = np.linspace(0.0, tf, 61)
    s = (t / tf)[:, None]
    assert_sample(
        trajectory.sample_many(t),
        q0 + (qf - q0) * (10 * s**3 - 15 * s**4 + 6 * s**5),
        (qf - q0) * (30 * s**2 - 60 * s**3 + 30 * s**4) / tf,
        (qf - q0) * (60 * s - 180 * s**2 + 120 * s**3) / tf**2,
        atol=1e-12,
    )
    zero = np.zeros(2)
    assert_sample(trajectory.sample(0.0), q0, zero, zero, atol=1e-12)
    assert_sample(trajectory.sample(tf), qf, zero, zero, atol=1e-12)


def test_line_is_a_rest_to_rest_straight_segment():
    start, end, duration = np.array([0.1, 0.2, 0.3]), np.array([0.5, -0.1, 0.9]), 1.5
    trajectory = Line(start, end, duration)
    zero = np.zeros(3)
    assert_sample(trajectory.sample(0.0), start, zero, zero, atol=1e-12)
    assert_sample(trajectory.sample(duration), end, zero, zero, atol=1e-12)
    t = np.linspace(0.0, duration, 31)
    s = MinimumJerk([0.0], [1.0], duration).sample_many(t)
    step = end - start
    assert_sample(
        trajectory.sample_many(t),
        start + s.value * step,
        s.derivative * step,
        s.second_derivative * step,
        atol=1e-15,
    )


# --- via points -----------------------------------------------------------------------------------


def test_via_points_pass_through_knots_with_given_end_velocities():
    v0, vf = np.array([0.3, -0.2]), np.array([0.0, 0.1])
    trajectory = ViaPoints(VIA_TIMES, VIA_POINTS, v0=v0, vf=vf)
    sample = trajectory.sample_many(VIA_TIMES)
    np.testing.assert_allclose(sample.value, VIA_POINTS, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sample.derivative[[0, -1]], [v0, vf], rtol=0, atol=1e-12)
    at_rest = ViaPoints(VIA_TIMES, VIA_POINTS).sample_many(VIA_TIMES[[0, -1]]).derivative
    np.testing.assert_allclose(at_rest, 0.0, rtol=0, atol=1e-12)


def test_via_points_are_c2_at_the_knots():
    trajectory = ViaPoints(VIA_TIMES, VIA_POINTS, v0=[0.3, -0.2], vf=[0.0, 0.1])
    knots = VIA_TIMES[1:-1]
    left = trajectory.sample_many(np.nextafter(knots, -np.inf))
    right = trajectory.sample_many(knots)
    for field_left, field_right in zip(left, right, strict=True):
        np.testing.assert_allclose(field_left, field_right, rtol=0, atol=1e-9)
    # The knots are real corners: the third derivative jumps, so the test above is not vacuous.
    jerk = 6.0 * trajectory.coefficients[:, 3]
    assert np.all(np.abs(np.diff(jerk, axis=0)) > 0.1)


def test_via_points_reproduce_a_cubic_exactly():
    c = np.array([[0.3, -1.0], [0.5, 0.2], [-0.4, 0.1], [0.2, -0.05]])  # c[k] multiplies t^k

    def cubic(t):
        t = t[:, None]
        return (
            c[0] + c[1] * t + c[2] * t**2 + c[3] * t**3,
            c[1] + 2 * c[2] * t + 3 * c[3] * t**2,
            2 * c[2] + 6 * c[3] * t,
        )

    times = np.array([0.0, 0.7, 1.1, 2.6, 3.0])
    trajectory = ViaPoints(times, cubic(times)[0], v0=c[1], vf=cubic(times)[1][-1])
    t = np.linspace(0.0, 3.0, 97)
    assert_sample(trajectory.sample_many(t), *cubic(t), atol=1e-12)


def test_two_via_points_equal_the_cubic():
    trajectory = ViaPoints([0.0, 2.0], [[0.0, 1.0], [1.0, -1.0]], v0=[0.5, 0.0], vf=[0.0, 1.0])
    cubic = Cubic([0.0, 1.0], [0.5, 0.0], [1.0, -1.0], [0.0, 1.0], 2.0)
    t = np.linspace(0.0, 2.0, 21)
    assert_sample(trajectory.sample_many(t), *cubic.sample_many(t), atol=1e-12)


# --- the report's references and the circle ------------------------------------------------------


def test_report_joint_sine_equals_the_report_closed_form():
    t = np.linspace(0.0, 30.0, 3001)
    pi = np.pi
    assert_sample(
        report_joint_sine().sample_many(t),
        np.stack([pi / 2 * np.sin(0.2 * t), pi / 3 - pi / 4 * np.cos(0.5 * t)], axis=1),
        np.stack([0.2 * pi / 2 * np.cos(0.2 * t), 0.5 * pi / 4 * np.sin(0.5 * t)], axis=1),
        np.stack([-(0.2**2) * pi / 2 * np.sin(0.2 * t), 0.5**2 * pi / 4 * np.cos(0.5 * t)], axis=1),
        atol=1e-14,
    )


def test_report_circle_equals_the_report_closed_form():
    t = np.linspace(0.0, 30.0, 3001)
    sin, cos = np.sin(0.2 * t), np.cos(0.2 * t)
    assert_sample(
        report_circle().sample_many(t),
        np.stack([0.4 + 0.3 * sin, 0.4 - 0.3 * cos], axis=1),
        np.stack([0.3 * 0.2 * cos, 0.3 * 0.2 * sin], axis=1),
        np.stack([-0.3 * 0.2**2 * sin, 0.3 * 0.2**2 * cos], axis=1),
        atol=1e-14,
    )


def test_circle_stays_on_its_circle_at_constant_speed():
    centre, radius, omega = np.array([0.1, 0.2, 0.3]), 0.25, -0.8
    u, w = np.array([1, 1, 0]) / SQRT2, np.array([-0.5, 0.5, SQRT2 / 2])
    circle = Circle(centre, radius, omega, axis_u=u, axis_w=w, phase=0.4)
    sample = circle.sample_many(np.linspace(0.0, 10.0, 101))
    offset = sample.value - centre
    np.testing.assert_allclose(np.linalg.norm(offset, axis=1), radius, rtol=1e-14)
    np.testing.assert_allclose(offset @ np.cross(u, w), 0.0, atol=1e-15)
    np.testing.assert_allclose(
        np.linalg.norm(sample.derivative, axis=1), radius * abs(omega), rtol=1e-14
    )
    np.testing.assert_allclose(sample.second_derivative, -(omega**2) * offset, atol=1e-15)
    np.testing.assert_allclose(
        circle.sample(0.0).value, centre + radius * (np.cos(0.4) * u + np.sin(0.4) * w)
    )
    assert circle.duration is None
    np.testing.assert_array_equal(report_circle().u, [1.0, 0.0])
    np.testing.assert_array_equal(report_circle().w, [0.0, 1.0])


# --- bad input ------------------------------------------------------------------------------------


Z2 = [0.0, 0.0]


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (
            lambda: Cubic([0, 0, 0], Z2, [1, 1], Z2, 8.0),
            r"Cubic: q0 has shape \(3,\), expected \(2,\) like qf",
        ),
        (lambda: Cubic(0.0, Z2, [1, 1], Z2, 8.0), r"Cubic: q0 has shape \(\), expected \(2,\)"),
        (
            lambda: Cubic(Z2, Z2, [[1, 1]], Z2, 8.0),
            r"Cubic: qf has shape \(1, 2\), expected a non-empty 1-D vector",
        ),
        (lambda: Cubic([], [], [], [], 8.0), r"Cubic: qf has shape \(0,\), expected a non-empty"),
        (
            lambda: Cubic(Z2, [0, np.nan], [1, 1], Z2, 8.0),
            r"Cubic: v0 must be finite, got \[ 0. nan\]",
        ),
        (lambda: Cubic(Z2, Z2, "ab", Z2, 8.0), "Cubic: qf must be real numbers, got 'ab'"),
        (lambda: Cubic(Z2, Z2, [[1, 2], [3]], Z2, 8.0), "Cubic: qf must be real numbers"),
        (lambda: Cubic(Z2, Z2, [1, 1], Z2, 0.0), r"Cubic: tf must be > 0, got 0\.0"),
        (lambda: Cubic(Z2, Z2, [1, 1], Z2, -2), r"Cubic: tf must be > 0, got -2\.0"),
        (lambda: Cubic(Z2, Z2, [1, 1], Z2, np.inf), "Cubic: tf must be finite, got inf"),
        (
            lambda: Cubic(Z2, Z2, [1, 1], Z2, [1.0, 2.0]),
            r"Cubic: tf has shape \(2,\), expected a scalar",
        ),
        (
            lambda: Quintic(Z2, Z2, Z2, [1, 1], Z2, [0.0], 1.0),
            r"Quintic: af has shape \(1,\), expected \(2,\) like qf",
        ),
        (
            lambda: MinimumJerk([0.0], [1, 1], 1.0),
            r"MinimumJerk: q0 has shape \(1,\), expected \(2,\) like qf",
        ),
        (lambda: MinimumJerk(Z2, [1, 1], 0), "MinimumJerk: tf must be > 0"),
        (
            lambda: ViaPoints([0, 1, 2], [0, 1, 2]),
            r"ViaPoints: points has shape \(3,\), expected \(K, dim\) with K >= 2",
        ),
        (lambda: ViaPoints([0], [[1, 2]]), r"ViaPoints: points has shape \(1, 2\), expected"),
        (
            lambda: ViaPoints([0, 1], [[0], [1], [2]]),
            r"ViaPoints: times has shape \(2,\), expected \(3,\) like the rows of points",
        ),
        (
            lambda: ViaPoints([0, 2, 1], [[0], [1], [2]]),
            r"ViaPoints: times must be strictly increasing, got \[0. 2. 1.\]",
        ),
        (lambda: ViaPoints([0, 1, 1], [[0], [1], [2]]), "times must be strictly increasing"),
        (lambda: ViaPoints([-1, 1], [[0], [1]]), r"ViaPoints: times\[0\] must be >= 0, got -1\.0"),
        (lambda: ViaPoints([0, np.nan], [[0], [1]]), "ViaPoints: times must be finite"),
        (lambda: ViaPoints([0, 1], [[0, 0], [1, np.inf]]), "ViaPoints: points must be finite"),
        (
            lambda: ViaPoints([0, 1], [[0, 0], [1, 1]], v0=[0, 0, 0]),
            r"ViaPoints: v0 has shape \(3,\), expected \(2,\) like points\[0\]",
        ),
        (lambda: ViaPoints([0, 1], [[0, 0], [1, 1]], vf=[0]), r"ViaPoints: vf has shape \(1,\)"),
        (
            lambda: Sine(Z2, [1.0], Z2, Z2),
            r"Sine: amplitude has shape \(1,\), expected \(2,\) like offset",
        ),
        (lambda: Sine(Z2, Z2, [1.0, np.inf], Z2), "Sine: omega must be finite"),
        (lambda: Circle(Z2, 0.0, 1.0), r"Circle: radius must be > 0, got 0\.0"),
        (lambda: Circle(Z2, -0.3, 1.0), r"Circle: radius must be > 0, got -0\.3"),
        (
            lambda: Circle([0, 0, 0, 0], 1.0, 1.0),
            r"Circle: centre has shape \(4,\), expected \(2,\) or \(3,\)",
        ),
        (lambda: Circle(Z2, 1.0, np.nan), "Circle: omega must be finite"),
        (lambda: Circle(Z2, 1.0, 1.0, phase="a"), "Circle: phase must be real numbers"),
        (
            lambda: Circle(Z2, 1.0, 1.0, axis_u=[2.0, 0.0]),
            r"Circle: axis_u must have unit length, got norm 2\.0",
        ),
        (
            lambda: Circle([0, 0, 0], 1.0, 1.0, axis_w=[0, 1]),
            r"Circle: axis_w has shape \(2,\), expected \(3,\) like centre",
        ),
        (
            lambda: Circle(Z2, 1.0, 1.0, axis_w=[1 / SQRT2, 1 / SQRT2]),
            "Circle: axis_u and axis_w must be orthogonal, got dot product 0.7071",
        ),
        (
            lambda: Line([0, 0], [1, 1, 1], 1.0),
            r"Line: start has shape \(2,\), expected \(3,\) like end",
        ),
        (lambda: Line([0, 0], [1, 1], 0.0), r"Line: duration must be > 0, got 0\.0"),
        (
            lambda: report_circle().sample_many(np.zeros((2, 2))),
            r"Circle: t has shape \(2, 2\), expected a 1-D array of times",
        ),
        (
            lambda: Cubic(Z2, Z2, [1, 1], Z2, 1.0).sample_many([0.0, np.nan]),
            "Cubic: t must be finite",
        ),
        (
            lambda: report_joint_sine().sample([0.0, 1.0]),
            r"Sine: t has shape \(2,\), expected a scalar",
        ),
        (lambda: Line([0], [1], 1.0).sample(None), "Line: t must be real numbers, got None"),
    ],
)
def test_bad_input_raises_invalid_argument(make, match):
    with pytest.raises(InvalidArgument, match=match):
        make()


# ---------------------------------------------------------------- the registry and the arms


def test_every_arm_s_defaults_name_references_of_the_right_space():
    from stack.model.catalogue import ARMS
    from stack.trajectories.registry import TRAJECTORIES

    for name, spec in ARMS.items():
        d = spec.defaults
        assert TRAJECTORIES[d.task_trajectory].space == "task", name
        assert TRAJECTORIES[d.joint_trajectory].space == "joint", name
        for trajectory, q0 in d.starts:
            assert trajectory in TRAJECTORIES and len(q0) == len(spec.home), name
            np.testing.assert_array_equal(d.start(trajectory), q0)
        assert d.start("no-such-reference") is None


def test_the_registry_builds_what_the_scenario_runs(two_link):
    from stack.errors import InvalidArgument, UnknownName
    from stack.model.catalogue import defaults
    from stack.task_space import TaskSpace
    from stack.trajectories.registry import build_trajectory

    # the catalogued arm's circle passes through its home pose's end effector
    circle = build_trajectory("circle", two_link, None, {"radius": 0.2}, defaults("two_link"))
    s = circle.sample_many(np.array([0.0]))
    np.testing.assert_allclose(s.value[0], TaskSpace(two_link).x(two_link.home), atol=1e-12)
    with pytest.raises(UnknownName, match="unknown trajectory 'spiral'; valid trajectories: "):
        build_trajectory("spiral", two_link, None, {})
    with pytest.raises(InvalidArgument, match="has no parameter size; its parameters: centre"):
        build_trajectory("circle", two_link, None, {"size": 1.0})
