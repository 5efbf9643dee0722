"""stack.plots and the plotting child: decimation keeps every line's envelope, the figures are
written (also by the forked child, which reports write errors and leaves no process)."""

import os

import numpy as np
import pytest

from stack.cli import plot_child
from stack.plots import MAX_POINTS, decimate, plane_coordinates, plot_run
from stack.scenario import Scenario, run


def test_decimation_keeps_the_envelope_and_the_ends():
    n = 200_001
    t = np.linspace(0.0, 100.0, n)
    rng = np.random.default_rng(0)
    y = np.column_stack((np.sin(t) + 0.01 * rng.normal(size=n), np.cos(3 * t)))
    y[123_457, 1] = 5.0  # a one-sample spike in the second column
    td, yd = decimate(t, y)
    assert len(td) <= MAX_POINTS + 2 and np.all(np.diff(td) > 0)
    assert td[0] == t[0] and td[-1] == t[-1]
    np.testing.assert_array_equal(yd.max(axis=0), y.max(axis=0))  # peaks, spike included
    np.testing.assert_array_equal(yd.min(axis=0), y.min(axis=0))
    # every kept row is a real sample
    rows = np.searchsorted(t, td)
    np.testing.assert_array_equal(y[rows], yd)
    short_t, short_y = decimate(t[:100], y[:100])  # untouched when short
    np.testing.assert_array_equal(short_t, t[:100])
    np.testing.assert_array_equal(short_y, y[:100])


def test_plane_coordinates_name_their_axes():
    angle = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    x = np.column_stack((np.zeros(50), np.cos(angle), np.sin(angle)))  # the world y-z plane
    ref, actual, labels = plane_coordinates(x, x)
    np.testing.assert_allclose(np.linalg.norm(ref, axis=1), 1.0, atol=1e-12)
    # the principal directions of a circle in the world y-z plane (their signs are LAPACK's)
    assert labels[0] in ("u [m] (along (0.00, 1.00, 0.00) in the world)",
                         "u [m] (along (0.00, -1.00, 0.00) in the world)")
    assert labels[1] in ("w [m] (along (0.00, 0.00, 1.00) in the world)",
                         "w [m] (along (0.00, 0.00, -1.00) in the world)")


@pytest.fixture(scope="module")
def task_log():
    log, _ = run(Scenario(duration=3.0))
    return log


def test_every_plot_is_written_in_and_out_of_process(task_log, tmp_path):
    names = ["joints.png", "joint_errors.png", "torques.png", "task_path.png", "task_errors.png"]
    inline = plot_run(task_log, tmp_path)
    assert [p.name for p in inline] == names
    child = plot_child.start()
    assert child.pid is not None  # Linux: a forked child
    out = tmp_path / "child"
    out.mkdir()
    paths = child.render(task_log, out)
    assert [p.name for p in paths] == names
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
        # drawn by the child or by its second process (every other plot): the same image
        assert p.read_bytes() == (tmp_path / p.name).read_bytes(), p.name
    assert child.pid is None  # waited for: no zombie left


def test_the_child_reports_a_write_error_and_a_cancel_leaves_nothing(task_log, tmp_path):
    child = plot_child.start()
    pid = child.pid
    with pytest.raises(OSError) as info:
        child.render(task_log, tmp_path / "no" / "such" / "folder")
    assert info.value.errno is not None and "No such file" in str(info.value)
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)  # already reaped
    child = plot_child.start()
    pid = child.pid
    child.cancel()
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)


def test_a_legend_goes_to_the_emptiest_corner():
    from stack.plots import _figure, _legend

    fig, ax = _figure()
    t = np.linspace(0.0, 1.0, 200)
    ax.plot(t, t, label="rising")  # crowds lower left and upper right
    _legend(ax)
    assert ax.get_legend()._loc in (2, 4)  # upper left or lower right (matplotlib's codes)
    fig, ax = _figure()
    ax.plot(t, 1 - t, label="falling")  # crowds upper left and lower right
    _legend(ax)
    assert ax.get_legend()._loc in (1, 3)  # upper right or lower left


def _children() -> list[int]:
    """This process's child processes (from /proc)."""
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == os.getpid():
                        kids.append(int(entry))
            except (OSError, ValueError):
                pass
    return kids


def test_a_run_that_fails_leaves_no_plotting_child(tmp_path, capsys):
    from stack.cli.track import main

    before = set(_children())
    # the plotting child is forked before the run; the run then fails (an unknown parameter)
    assert main(["--trajectory", "circle", "--param", "size=2", "--out", str(tmp_path)]) == 2
    assert "no parameter size" in capsys.readouterr().err
    assert set(_children()) <= before


def test_the_joints_plot_draws_the_position_limits_a_run_comes_near(task_log, tmp_path):
    from stack.plots import limits_in_view
    from stack.presets import preset

    assert limits_in_view(task_log) == []  # the 2-DOF arm's ±2π limits are far away
    log, _ = run(preset("limits-panda-joint").replace(duration=4.0))
    assert limits_in_view(log) == [(3, -3.0718), (3, -0.0698)]  # joint 4, both of its limits
    paths = plot_run(log, tmp_path)
    assert (tmp_path / "joints.png") in paths


def test_what_lies_beyond_every_torque_limit_is_shaded():
    from stack.plots import _beyond_bands, _figure

    fig, ax = _figure()
    ax.plot([0, 1], [-200, 200])
    view = ax.get_ylim()
    _beyond_bands(ax, [150, 28, -150, -28])
    spans = [p for p in ax.patches]
    assert len(spans) == 2 and ax.get_ylim() == view  # above +150 and below −150, same view
    heights = sorted(p.get_y() for p in spans)
    assert np.isclose(heights[0], view[0]) and np.isclose(heights[1], 150)
