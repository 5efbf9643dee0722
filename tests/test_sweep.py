"""scripts/sweep.py and stack.sweep: points, backends, files, resuming, divergence, plots."""

import csv
import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import signal_when_ready

from stack.cli.sweep import main
from stack.scenario import Scenario
from stack.sweep import (
    SweepSpec,
    apply_point,
    columns,
    parse_grid,
    parse_random,
    point_seed,
    read_results,
    run_sweep,
)

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "sweep.py"

# joint computed torque on the report's sine, perfect model: the error obeys
# ë + Kd ė + Kp e = 0, so the linearisation's max Re λ is known in closed form
CT = Scenario(space="joint", controller="computed-torque", duration=1.5, torque_limit="none")
CT_GRID = SweepSpec(grid=(parse_grid("kp=4:9:2"), parse_grid("kd=5:10:2")))


def cells(path: Path) -> list[list[str]]:
    with path.open(newline="") as fh:
        return list(csv.reader(fh))


def max_real_root(kp: float, kd: float) -> float:
    return float(np.max(np.roots([1.0, kd, kp]).real))


# ----------------------------------------------------------------------------- points
def test_grid_points_are_the_product_in_flag_order():
    spec = SweepSpec(grid=(parse_grid("kp=1:3:3"), parse_grid("kd=10:20:2")))
    points = spec.points()
    assert spec.size == 6 and [p.index for p in points] == list(range(6))
    assert [tuple(p.values.values()) for p in points] == [
        (1.0, 10.0), (1.0, 20.0), (2.0, 10.0), (2.0, 20.0), (3.0, 10.0), (3.0, 20.0)]
    assert [p.seed for p in points] == [point_seed(0, i) for i in range(6)]
    assert len({p.seed for p in points}) == 6  # distinct per point


def test_random_points_are_drawn_up_front_from_the_seed():
    spec = SweepSpec(random=(parse_random("kp=1:50"), parse_random("payload=0:2")), samples=5,
                     seed=7)
    a, b = spec.points(), spec.points()
    assert [p.values for p in a] == [p.values for p in b]
    expected = np.random.default_rng(7).uniform([1, 0], [50, 2], size=(5, 2))
    np.testing.assert_array_equal([list(p.values.values()) for p in a], expected)
    other = SweepSpec(random=spec.random, samples=5, seed=8).points()
    assert other[0].values != a[0].values and other[0].seed != a[0].seed


def test_apply_point_maps_every_parameter():
    base = Scenario(friction=(0.1, 0.2), mass_scale=1.0)
    s = apply_point(base, {"kp": 9.0, "friction_c": 0.5, "q0_offset": -0.1, "dt": 0.005,
                           "mass_scale": 1.3, "payload": 0.4}, seed=11)
    assert (s.kp, s.friction, s.q0_offset, s.dt, s.mass_scale, s.payload, s.seed) == (
        9.0, (0.1, 0.5), -0.1, 0.005, 1.3, 0.4, 11)
    assert base.friction == (0.1, 0.2)  # the base is not modified


# ----------------------------------------------------------------------------- backends
def test_local_processes_and_dask_cluster_give_identical_tables(tmp_path):
    import distributed  # noqa: F401  (the test extra installs it; missing, this test fails)

    local = run_sweep(CT, CT_GRID, tmp_path / "local", workers=2, plot=False)
    dask = run_sweep(CT, CT_GRID, tmp_path / "dask", workers=2, dask="local", plot=False)
    inline = run_sweep(CT, CT_GRID, tmp_path / "inline", workers=1, plot=False)
    a = cells(local.csv)
    assert a[0] == columns(["kp", "kd"]) and len(a) == 5
    assert a == cells(dask.csv) == cells(inline.csv)  # every cell, floats to the last digit
    for row in local.rows:
        assert row["diverged"] is False and row["error"] is None
        assert row["task_rms"] is None  # no task space
        assert row["linear_stable"] is True
        assert row["max_real_eig"] == pytest.approx(max_real_root(row["kp"], row["kd"]),
                                                    abs=1e-6)
    rms = {(r["kp"], r["kd"]): r["joint_rms"] for r in local.rows}
    assert rms[(9.0, 10.0)] < rms[(4.0, 5.0)]  # stiffer gains track better
    spec = json.loads((tmp_path / "dask" / "sweep.json").read_text())
    assert spec["status"] == "complete" and spec["parameters"] == ["kp", "kd"]
    assert spec["identity"]["sweep"]["grid"][0] == {"name": "kp", "start": 4.0, "stop": 9.0,
                                                    "count": 2}


# ----------------------------------------------------------------------------- resuming
class Interrupt:
    """on_row hook: Ctrl-C after ``after`` rows; records the points it saw."""

    def __init__(self, after=None):
        self.after, self.seen = after, []

    def __call__(self, row):
        self.seen.append(row["point"])
        if self.after is not None and len(self.seen) >= self.after:
            raise KeyboardInterrupt


def test_interrupted_sweep_resumes_without_duplicates_or_gaps(tmp_path):
    spec = SweepSpec(grid=(parse_grid("kp=2:8:3"), parse_grid("kd=3:9:3")))
    base = CT.replace(duration=1.0)
    out = tmp_path / "s"
    first = Interrupt(after=3)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(base, spec, out, workers=2, plot=False, on_row=first)
    journal = cells(out / "results.partial.csv")
    assert len(journal) == 1 + 3 and not (out / "results.csv").exists()
    assert sorted(int(r[0]) for r in journal[1:]) == sorted(first.seen)
    assert json.loads((out / "sweep.json").read_text())["status"] == "interrupted"
    with (out / "results.partial.csv").open("a") as fh:
        fh.write("7,8.0,6.0,123,0.1")  # a line torn by a kill: ignored, point 7 still runs

    second = Interrupt()
    result = run_sweep(base, spec, out, workers=2, plot=False, on_row=second)
    assert result.resumed == 3 and result.ran == 6
    assert sorted(first.seen + second.seen) == list(range(9))  # each point run exactly once
    table = cells(out / "results.csv")
    assert [int(r[0]) for r in table[1:]] == list(range(9))
    assert not (out / "results.partial.csv").exists()
    fresh = run_sweep(base, spec, tmp_path / "fresh", workers=1, plot=False)
    assert table == cells(fresh.csv)  # resumed = uninterrupted, cell by cell

    third = Interrupt()
    again = run_sweep(base, spec, out, workers=2, plot=False, on_row=third)
    assert third.seen == [] and again.resumed == 9 and cells(again.csv) == table


def _signal_after_two_rows(out: Path, signum: int):
    cmd = [sys.executable, str(SCRIPT), "--space", "joint", "--torque-limit", "none",
           "--grid", "kp=1:20:8", "--grid", "kd=2:20:8", "--duration", "8", "--workers", "2",
           "--no-plot", "--out", str(out)]
    journal = out / "results.partial.csv"

    def two_rows() -> bool:
        return journal.exists() and len(journal.read_text().splitlines()) >= 2

    code, _, stderr, _ = signal_when_ready(cmd, two_rows, signum)
    return cmd, code, stderr, journal


def test_sigint_keeps_finished_points_and_rerun_completes(tmp_path):
    out = tmp_path / "s"
    cmd, code, stderr, journal = _signal_after_two_rows(out, signal.SIGINT)
    assert code == 130, stderr
    assert "interrupted (SIGINT): " in stderr and "Traceback" not in stderr
    assert len(stderr.strip().splitlines()) == 1
    saved = [int(r[0]) for r in cells(journal)[1:]]
    # (64 points: enough that the workers cannot finish them all in one burst of rows between
    # two looks at the journal, which made the 16-point version of this test flaky)
    assert 1 <= len(saved) < 64 and len(set(saved)) == len(saved)

    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr
    assert f"({64 - len(saved)} run now, {len(saved)} already done)" in rerun.stdout
    assert [int(r[0]) for r in cells(out / "results.csv")[1:]] == list(range(64))


def test_sigterm_stops_the_sweep_as_ctrl_c_does(tmp_path):
    out = tmp_path / "s"
    _, code, stderr, journal = _signal_after_two_rows(out, signal.SIGTERM)
    assert code == 143, stderr
    line = stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    saved = len(cells(journal)) - 1
    assert line == (f"sweep.py: interrupted (SIGTERM): {saved} of 64 points saved in {out}; "
                    f"run the same command with --out {out} to resume")
    assert json.loads((out / "sweep.json").read_text())["status"] == "interrupted"


def test_an_interrupt_before_any_point_names_no_folder(tmp_path, capsys, monkeypatch):
    import stack.sweep.core as core

    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(core, "validate", interrupted)
    out = tmp_path / "never"
    assert main(["--space", "joint", "--grid", "kp=1:2:2", "--out", str(out)]) == 130
    assert capsys.readouterr().err == (
        "sweep.py: interrupted (SIGINT) before any point ran; nothing written\n")
    assert not out.exists()


def test_a_huge_grid_is_refused_before_it_is_made(tmp_path, capsys):
    import tracemalloc

    out = tmp_path / "s"
    args = ["--space", "joint", "--grid", "kp=1:10:10000", "--grid", "kd=1:10:10000",
            "--out", str(out)]
    tracemalloc.start()
    try:
        assert main(args) == 2
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert capsys.readouterr().err == (
        "sweep.py: error: the sweep has 100,000,000 points (one rollout each), above the limit "
        "of 100,000: use fewer values, or raise the limit with --max-points N\n")
    assert peak < 20e6 and not out.exists()  # (the grid itself would be 10⁸ points)
    assert SweepSpec(grid=(parse_grid("kp=1:2:300"), parse_grid("kd=1:2:300")),
                     max_points=90_000).size == 90_000  # raised explicitly: accepted


@pytest.mark.parametrize("name, content", [
    ("results.csv", bytes(range(256)) * 4),
    ("results.csv", b"point,kp\x00,seed\n"),
    ("results.partial.csv", b"\xff\xfe\x00binary"),
    ("sweep.json", b"\x89PNG\r\n\x1a\n"),
    ("sweep.json", b"[1, 2]"),
])
def test_corrupt_resume_files_are_one_line(tmp_path, capsys, name, content):
    args = ["--space", "joint", "--grid", "kp=2:4:2", "--duration", "0.5", "--workers", "1",
            "--no-plot", "--quiet", "--out", str(tmp_path)]
    assert main(args) == 0
    (tmp_path / name).write_bytes(content)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"sweep.py: error: {tmp_path / name}"), err
    assert "Traceback" not in err


def test_an_unwritable_sweep_folder_is_one_line(tmp_path, capsys, monkeypatch):
    import stack.sweep.results as results

    def read_only(directory, description):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(results, "write_spec", read_only)
    monkeypatch.setattr("stack.sweep.core.check_or_write_spec",
                        lambda d, desc: read_only(d, desc))
    assert main(["--space", "joint", "--grid", "kp=2:4:2", "--out", str(tmp_path / "s")]) == 2
    assert capsys.readouterr().err == (
        f"sweep.py: error: cannot write the sweep to {tmp_path / 's'}: Permission denied\n")


def test_same_folder_with_a_different_sweep_is_refused(tmp_path, capsys):
    args = ["--space", "joint", "--grid", "kp=2:4:2", "--duration", "0.5", "--workers", "1",
            "--no-plot", "--quiet", "--out", str(tmp_path)]
    assert main(args) == 0
    assert main([*args[:3], "kp=2:4:3", *args[4:]]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a different sweep" in err[0] and "sweep.grid" in err[0]
    assert main([*args, "--duration", "0.6"]) == 2  # a fixed setting changed
    assert len(read_results(tmp_path / "results.csv")) == 2  # untouched


# ----------------------------------------------------------------------------- failures
def test_a_diverging_point_is_recorded_and_the_sweep_goes_on(tmp_path):
    # kd·dt = 100 > 2: explicit integration of the error dynamics blows up at kd = 10000,
    # while the continuous-time linearisation calls it stable (the map marks the disagreement)
    args = ["--space", "joint", "--grid", "kd=4:10000:2", "--torque-limit", "none",
            "--dt", "0.01", "--duration", "1", "--workers", "1", "--no-plot", "--quiet",
            "--out", str(tmp_path)]
    assert main(args) == 0
    calm, wild = read_results(tmp_path / "results.csv")
    assert (calm["kd"], wild["kd"]) == (4.0, 10000.0)
    assert calm["diverged"] is False and calm["error"] is None
    assert np.isfinite(calm["joint_rms"]) and calm["joint_final"] < calm["joint_max"]
    assert wild["diverged"] is True
    assert wild["error"].startswith("simulation diverged at t = ")
    assert wild["linear_stable"] is True
    assert wild["max_real_eig"] == pytest.approx(max_real_root(4.0, 10000.0), abs=1e-6)


def test_a_point_that_raises_is_recorded(tmp_path):
    # kp = 0 is refused by the controller's gain check: that point's row says so
    spec = SweepSpec(grid=(parse_grid("kp=0:4:2"),))
    result = run_sweep(CT.replace(duration=0.5), spec, tmp_path, workers=1, plot=False)
    bad, good = result.rows
    assert bad["error"] == "gain kp must be positive, got [0.0, 0.0]"
    assert bad["diverged"] is None and bad["joint_rms"] is None
    assert good["error"] is None and good["diverged"] is False


# ----------------------------------------------------------------------------- CLI
@pytest.mark.parametrize(
    "args, words",
    [
        (["--grid", "kq=1:2:3"], ["unknown --grid parameter 'kq'", "q0_offset", "friction_b"]),
        (["--grid", "kp=1:2"], ["NAME=START:STOP:COUNT"]),
        (["--grid", "kp=1:2:0"], ["COUNT must be ≥ 1"]),
        (["--grid", "kp=1:x:3"], ["STOP 'x' is not a number"]),
        (["--random", "kd=5:1"], ["LOW must be below HIGH"]),
        (["--random", "mass"], ["--random takes NAME=LOW:HIGH"]),
        (["--space", "joint", "--grid", "ki=1:2:2"], ["cannot sweep ki", "takes kp, kd"]),
        (["--grid", "kp=1:2:2", "--kp", "3"], ["kp is both swept and fixed"]),
        ([], ["give at least one --grid"]),
        (["--grid", "kp=1:2:2", "--workers", "0"], ["--workers must be ≥ 1"]),
        (["--grid", "kp=1:2:2", "--robot", "ur55"], ["unknown robot 'ur55'", "two_link"]),
    ],
)
def test_user_mistakes_exit_2_with_one_line(args, words, tmp_path, capsys):
    assert main([*args, "--out", str(tmp_path / "o"), "--no-plot"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    for word in words:
        assert word in lines[0], lines[0]
    assert not (tmp_path / "o").exists()


def test_bad_grid_on_the_command_line(tmp_path):
    result = subprocess.run([sys.executable, str(SCRIPT), "--grid", "kp=1:2:x", "--out",
                             str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "sweep.py: error: --grid 'kp=1:2:x': COUNT 'x' must be a whole number ≥ 1"]
    help_text = subprocess.run([sys.executable, str(SCRIPT), "--help"], capture_output=True,
                               text=True, timeout=60).stdout
    for phrase in ("--grid NAME=START:STOP:COUNT", "--random NAME=LOW:HIGH", "--samples",
                   "--dask ADDRESS", "--workers", "--out", "q0_offset", "friction_c", "[kg]"):
        assert phrase in help_text, phrase


def test_plots_are_written(tmp_path):
    two = tmp_path / "two"
    args = ["--space", "joint", "--grid", "kp=2:8:2", "--grid", "kd=3:9:2", "--duration", "0.5",
            "--workers", "1", "--quiet", "--out", str(two)]
    assert main(args) == 0
    for name in ("heatmap.png", "sensitivity.png"):
        data = (two / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    one = tmp_path / "one"
    assert main(["--space", "joint", "--random", "q0_offset=-0.2:0.2", "--samples", "3",
                 "--duration", "0.5", "--workers", "1", "--quiet", "--out", str(one)]) == 0
    assert (one / "sensitivity.png").stat().st_size > 10_000
    assert not (one / "heatmap.png").exists()  # a map needs two parameters
    rows = read_results(one / "results.csv")
    assert len(rows) == 3 and all(-0.2 <= r["q0_offset"] < 0.2 for r in rows)


def test_plot_axes_carry_the_parameters_units():
    from stack.controllers import LAWS
    from stack.sweep.plots import axis_label

    assert axis_label("payload") == "payload [kg]"
    assert axis_label("friction_b") == "friction_b [N·m·s/rad]"
    assert axis_label("dt") == "dt [s]"
    assert axis_label("kp") == "kp [the controller's units]"
    units = LAWS["computed-torque"].flag_units
    assert (axis_label("kp", units), axis_label("kd", units)) == ("kp [1/s²]", "kd [1/s]")
    assert LAWS["backstepping"].flag_units == {"kp": "1/s", "kd": "1/s"}  # k1, k2 by flag
    assert LAWS["task-pid-gravity"].flag_units["ki"] == "N/(m·s)"
