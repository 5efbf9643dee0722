"""scripts/track.py: outputs, presets, overrides, exit statuses and one-line errors."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stack.cli.track import main
from stack.output.log import load_csv
from stack.presets import PRESETS

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "track.py"


def track(*args, cwd=None):
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, cwd=cwd, timeout=120
    )


@pytest.fixture(scope="module")
def task_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("task")
    result = track("--space", "task", "--out", str(out))
    return result, out


def test_main_job_prints_summary_and_writes_outputs(task_run):
    result, out = task_run
    assert result.returncode == 0, result.stderr
    assert "task error  [mm]" in result.stdout and "real-time factor" in result.stdout
    import re

    # the simulation's time and the whole process's beside it (the process's includes Python's
    # start, the imports, the files and the plots)
    simulated, whole = re.search(r"simulation ([\d.e-]+) s .* whole run ([\d.]+) s",
                                 result.stdout).groups()
    assert 0 < float(simulated) < float(whole) < 120
    from stack.controllers import kernels

    backend = "[compiled]" if kernels.EXTENSION is not None else "[python]"
    assert f"two_link · OperationalSpace('two_link', kp=4, kd=4) {backend}" in result.stdout
    for name in ("log.csv", "log.npz", "summary.json", "joints.png", "joint_errors.png",
                 "torques.png", "task_path.png", "task_errors.png"):
        path = out / name
        assert path.is_file() and path.stat().st_size > 1000, name
    assert (out / "task_path.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_main_job_tracks_the_circle(task_run):
    # operational space, Kp = Kd = 4 (critically damped, time constant 0.5 s) from 0.49 m off
    # the circle: after 30 s (60 time constants) only the zero-order-hold error of dt = 10 ms
    # remains, a few mm; the RMS over the run is dominated by the 2-3 s transient.
    summary = json.loads((task_run[1] / "summary.json").read_text())
    task = summary["metrics"]["task"]
    assert task["max"] == pytest.approx(0.4879, abs=1e-3)  # the initial offset
    assert task["final"] < 5e-3
    assert 0.03 < task["rms"] < 0.1
    s = summary["settings"]
    assert (s["robot"], s["controller"], s["integrator"], s["dt"]) == (
        "two_link", "operational-space", "rk4", 0.01)
    assert s["gains"] == {"kp": [4.0, 4.0], "kd": [4.0, 4.0]}
    assert s["initial_state"]["q0"] == pytest.approx([-np.pi / 4, np.pi / 3])


def test_log_csv_contract(task_run):
    out = task_run[1]
    header = (out / "log.csv").read_text().splitlines()[0]
    assert header == ("t,q1,q2,v1,v2,tau1,tau2,tau_cmd1,tau_cmd2,q_ref1,q_ref2,"
                      "x1,x2,x_ref1,x_ref2")
    columns = load_csv(out / "log.csv")
    npz = np.load(out / "log.npz")
    assert len(columns["t"]) == 3001
    np.testing.assert_array_equal(columns["q1"], npz["q"][:, 0])  # full precision round trip
    np.testing.assert_array_equal(columns["x_ref2"], npz["x_ref"][:, 1])
    np.testing.assert_allclose(columns["t"], np.arange(3001) * 0.01, atol=1e-12)


def test_joint_space_run(tmp_path):
    assert main(["--space", "joint", "--out", str(tmp_path), "--no-plot", "--quiet"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["settings"]["controller"] == "computed-torque"
    assert summary["settings"]["trajectory"] == "report-sine"
    assert "task" not in summary["metrics"]
    assert summary["metrics"]["joint"]["final"] < 0.03  # ZOH error of Kp = 4 at dt = 10 ms
    assert not list(tmp_path.glob("*.png"))  # --no-plot


@pytest.mark.parametrize("name", sorted(n for n in PRESETS if n.startswith("report-")))
def test_every_preset_runs_end_to_end(tmp_path, name):
    assert main(["--preset", name, "--out", str(tmp_path), "--no-plot", "--quiet"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    s = summary["settings"]
    assert s["preset"] == name and s["integrator"] == "report" and s["torque_limit"] is None
    m = summary["metrics"]
    tracked = m["task"] if "task" in m else m["joint"]
    assert np.isfinite(tracked["rms"]) and not m["diverged"]
    # every preset except the open-loop ones (E1: constant offset, E5/E9: drift) converges
    # below 2 cm (or 0.02 rad); the bounds per experiment are in tests/test_presets.py
    if name not in ("report-e1", "report-e5", "report-e9", "report-e11"):
        assert tracked["final"] < 0.02


def test_flags_override_presets(tmp_path):
    code = main(["--preset", "report-e6", "--kp", "9", "--kd", "6", "--duration", "2",
                 "--integrator", "rk4", "--out", str(tmp_path), "--no-plot", "--quiet"])
    assert code == 0
    s = json.loads((tmp_path / "summary.json").read_text())["settings"]
    assert s["gains"] == {"kp": [9.0, 9.0], "kd": [6.0, 6.0]}
    assert (s["duration"], s["integrator"], s["preset"]) == (2.0, "rk4", "report-e6")
    assert s["initial_state"]["q0"] == pytest.approx([0, np.pi / 12])  # the preset's, kept


def test_preset_settings_for_another_trajectory_or_law_do_not_carry_over(tmp_path):
    # report-e4 sets line parameters and report-e2 sets kp; neither applies once replaced
    for args in (["--preset", "report-e4", "--trajectory", "line", "--param", "goal=-0.5,1.5"],
                 ["--preset", "report-e2", "--controller", "kinematic-open"]):
        assert main([*args, "--out", str(tmp_path), "--no-plot", "--quiet", "--overwrite"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())["settings"]
    assert s["controller"] == "kinematic-open" and s["gains"] == {}


def test_out_that_is_a_file_exits_2_before_running(tmp_path):
    target = tmp_path / "afile"
    target.write_text("")
    result = track("--out", str(target), "--no-plot")
    assert result.returncode == 2 and "is a file" in result.stderr
    assert target.read_text() == ""


def test_per_axis_gains_and_friction_and_mismatch(tmp_path):
    code = main(["--space", "joint", "--kp", "4,9", "--kd", "4,6", "--friction", "0.5", "0",
                 "--mismatch", "1.2", "0.5", "--duration", "1", "--out", str(tmp_path),
                 "--no-plot", "--quiet"])
    assert code == 0
    s = json.loads((tmp_path / "summary.json").read_text())["settings"]
    assert s["gains"] == {"kp": [4.0, 9.0], "kd": [4.0, 6.0]}
    assert s["friction"] == {"b": [0.5, 0.5], "c": [0.0, 0.0], "source": "given",
                             "compensated": False, "integration": "explicit"}
    assert s["mismatch"] == {"mass_scale": 1.2, "payload": 0.5}


def test_default_out_dir_never_overwrites(tmp_path):
    for _ in range(2):
        result = track("--space", "joint", "--duration", "0.5", "--no-plot", "--quiet",
                       cwd=tmp_path)
        assert result.returncode == 0, result.stderr
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2 and all((r / "summary.json").is_file() for r in runs)


@pytest.mark.parametrize(
    "args, words",
    [
        (["--robot", "ur55"], ["unknown robot 'ur55'", "two_link"]),
        (["--ee", "hand"], ["unknown frame 'hand'", "tip"]),
        (["--controller", "pidd"], ["unknown controller 'pidd'", "pid-gravity"]),
        (["--preset", "report-e13"], ["unknown preset 'report-e13'", "report-e12"]),
        (["--trajectory", "spiral"], ["unknown trajectory 'spiral'", "circle"]),
        (["--kp", "four"], ["malformed number"]),
        (["--kp", "-4"], ["gain kp must be positive"]),
        (["--kp", "1,2,3"], ["gain kp has 3 values, expected 1 or 2"]),
        (["--q0", "0.1,0.2,0.3"], ["q0 has shape (3,), expected (2,)"]),
        (["--trajectory", "circle", "--param", "radius=2"], ["unreachable", "reachable radii"]),
        (["--urdf", "/nonexistent/arm.urdf"], ["does not exist"]),
        (["--space", "joint", "--ki", "1"], ["takes kp, kd; ki given"]),
        (["--integrator", "euler"], ["invalid choice", "rk4"]),
        (["--dt", "-0.01"], ["dt must be a positive"]),
        (["--trajectory", "circle", "--param", "size=2"], ["no parameter size", "radius"]),
        (["--trajectory", "circle", "--param", "omega=1,2"], ["omega takes one number"]),
        (["--trajectory", "circle", "--param", "normal=1,0"], ["drop --param normal"]),
        (["--robot", "ur5", "--trajectory", "circle", "--param", "normal=0,0,0"],
         ["non-zero 3-vector"]),
        (["--space", "joint", "--trajectory", "sine", "--param", "amplitude=1,2,3"],
         ["amplitude has shape (3,), expected (2,)"]),
        (["--controller", "kinematic-p", "--friction", "1", "0"], ["would have no effect"]),
        (["--space", "joint", "--elbow", "-1"], ["--elbow chooses the IK branch"]),
        (["--space", "joint", "--controller", "pid-gravity", "--anti-windup", "clamp",
          "--torque-limit", "none"], ["has none"]),
        (["--urdf", "/tmp"], ["is a folder"]),
        (["--html", "/nonexistent/d/x.html"], ["does not exist"]),
        (["--task", "pose"], ["has 2 coordinates", "'pose' has 6"]),
        (["--space", "joint", "--controller", "feed-forward", "--backend", "compiled"],
         ["no compiled kernel for 'feed-forward'", "without a compiled kernel"]),
        (["--space", "joint", "--controller", "pid-gravity", "--anti-windup", "clamp",
          "--torque-limit", "5", "--backend", "compiled"], ["runs only in the Python body"]),
        (["--backend", "fast"], ["invalid choice: 'fast'", "auto", "compiled", "python"]),
    ],
)
def test_user_mistakes_exit_2_with_one_line(args, words, tmp_path):
    result = track(*args, "--out", str(tmp_path / "o"), "--no-plot")
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for word in words:
        assert word in lines[0], lines[0]


def test_malformed_urdf_exits_2(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'>")
    result = track("--urdf", str(bad), "--no-plot")
    assert result.returncode == 2 and "not well-formed XML" in result.stderr


def test_diverging_run_exits_1_and_keeps_partial_log(tmp_path):
    # computed torque with kd·dt = 100 > 2: explicit integration of the error dynamics blows up
    result = track("--space", "joint", "--kd", "10000", "--torque-limit", "none",
                   "--out", str(tmp_path), "--no-plot")
    assert result.returncode == 1
    assert "diverged at t = " in result.stderr and "Traceback" not in result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["metrics"]["diverged"] is True
    t_div = summary["divergence"]["time"]
    rows = load_csv(tmp_path / "log.csv")
    assert 0 < len(rows["t"]) < 3001
    assert rows["t"][-1] <= t_div + 1e-12
    assert np.all(np.isfinite(rows["q1"]))


def test_listings():
    for flag, word in (("--list-controllers", "backstepping"), ("--list-presets", "report-e12"),
                       ("--list-trajectories", "report-circle"), ("--list-robots", "panda")):
        result = track(flag)
        assert result.returncode == 0 and word in result.stdout


def test_help_documents_units_and_defaults():
    text = " ".join(track("--help").stdout.split())  # argparse wraps lines
    for phrase in (
        "--dt S control and integration step [s] (default 0.01)",
        "--duration S run length [s] (default 30)",
        "--integrator {report,semi-implicit,rk4} integration scheme (default rk4",
        "'urdf' (the effort limits, default), 'none', or limits [N·m]",
        "viscous B [N·m·s/rad] and Coulomb C [N·m]",
        "a payload [kg] at the end effector",
        "--gravity, --no-gravity gravity 9.81 m/s² along −z (default on)",
    ):
        assert phrase in text, phrase


def test_both_scripts_state_each_default_once_in_one_style():
    import re

    for script in ("track.py", "sweep.py"):
        text = subprocess.run([sys.executable, str(ROOT / "scripts" / script), "--help"],
                              capture_output=True, text=True, timeout=60).stdout
        text = " ".join(text.split())
        assert "(default: " not in text, script  # argparse's own, beside ours
        text = text[text.index("options:"):]  # the flags' help, not the usage line
        for flag in ("--duration", "--dt", "--integrator", "--space"):
            help_text = re.search(rf"{flag} \S+ (.*?)(?= --|$)", text).group(1)
            assert help_text.count("(default") == 1, (script, flag, help_text)


def test_small_messages_name_the_choices(capsys, tmp_path):
    assert main(["--torque-limit", "urdff", "--out", str(tmp_path / "o")]) == 2
    assert ("--torque-limit 'urdff': give 'urdf' (the effort limits), 'none', or limits [N·m]"
            in capsys.readouterr().err)
    assert main(["--list-controllers"]) == 0
    listed = capsys.readouterr().out
    assert "backstepping" in listed and "gains: kp (k1), kd (k2)" in listed
    assert "computed-torque" in listed and "gains: kp, kd;" in listed


def test_a_bare_html_name_goes_into_the_run_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "run"
    assert main(["--space", "task", "--duration", "1", "--no-plot", "--quiet", "--out",
                 str(out), "--html", "replay.html"]) == 0
    assert (out / "replay.html").stat().st_size > 100_000
    assert not (tmp_path / "replay.html").exists()
    # a path stays a path: ./x.html and sub/x.html are where they say
    (tmp_path / "sub").mkdir()
    for n, (given, where) in enumerate((("./here.html", tmp_path / "here.html"),
                                        ("sub/there.html", tmp_path / "sub" / "there.html"))):
        assert main(["--space", "task", "--duration", "1", "--no-plot", "--quiet", "--out",
                     str(tmp_path / f"run{n + 2}"), "--html", given]) == 0
        assert where.is_file(), given


def _meshcat_children() -> list[str]:
    out = subprocess.run(["pgrep", "-f", "meshcat_server.py"], capture_output=True, text=True)
    return out.stdout.split()


def test_html_replay_is_self_contained(tmp_path):
    html = tmp_path / "run.html"
    result = track("--space", "task", "--duration", "2", "--html", str(html), "--out",
                   str(tmp_path / "o"), "--no-plot", "--quiet")
    assert result.returncode == 0, result.stderr
    text = html.read_text()
    assert len(text) > 100_000 and "<script" in text
    from stack.viz.html_page import remote_urls

    assert remote_urls(text) == []


def test_viz_without_a_terminal_plays_and_stops_its_server(tmp_path):
    before = set(_meshcat_children())
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--space", "joint", "--duration", "1", "--viz",
         "--speed", "20", "--out", str(tmp_path), "--no-plot"],
        stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "meshcat: open http://127.0.0.1:" in result.stdout
    assert set(_meshcat_children()) - before == set()  # the server it started is gone


def test_bad_speed_exits_2():
    result = track("--viz", "--speed", "0", "--no-plot")
    assert result.returncode == 2 and "--speed must be positive" in result.stderr


def test_log_every_thins_the_files_not_the_metrics(tmp_path):
    full, thin = tmp_path / "full", tmp_path / "thin"
    assert main(["--space", "task", "--duration", "5", "--quiet", "--out", str(full)]) == 0
    assert main(["--space", "task", "--duration", "5", "--quiet", "--log-every", "7",
                 "--out", str(thin)]) == 0
    a, b = np.load(full / "log.npz"), np.load(thin / "log.npz")
    rows = np.append(np.arange(0, 501, 7), 500)  # every 7th of the 501 steps, and the last
    assert len(b["t"]) == len(rows) == 73
    for name in ("t", "q", "v", "tau", "x", "x_ref"):
        np.testing.assert_array_equal(b[name], a[name][rows])
    assert len(load_csv(thin / "log.csv")["t"]) == 73
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (full, thin))
    assert sb["metrics"] == sa["metrics"]  # from every step, not from the rows kept
    assert sb["steps"] == sa["steps"] == 501
    assert (sb["settings"]["log_every"], sb["settings"]["logged_rows"]) == (7, 73)
    assert (thin / "task_errors.png").stat().st_size > 10_000


@pytest.mark.parametrize("value", ["0", "-3"])
def test_log_every_must_be_positive(value, tmp_path, capsys):
    assert main(["--log-every", value, "--out", str(tmp_path / "o")]) == 2
    assert "--log-every takes a whole number ≥ 1" in capsys.readouterr().err


def _processes_with(marker: str) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if marker.encode() in (entry / "cmdline").read_bytes():
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


@pytest.mark.parametrize("args", [
    ["--robot", "nope"],  # a user's mistake, after the early fork
    ["--space", "sideways"],  # argparse refuses it
    ["--list-robots"],  # a listing: no fork
    ["--duration", "0.5", "--quiet"],  # a run: the early child draws the plots
])
def test_the_early_plotting_child_is_always_reaped(args, tmp_path):
    """scripts/track.py forks its plotting child before parsing its flags; whatever the flags
    do, no process of the run is left once it has exited, and a run still gets its plots."""
    out = tmp_path / "run-early-child"
    result = track(*args, "--out", str(out))
    assert result.returncode in (0, 2), result.stderr
    assert _processes_with(str(out)) == []
    if result.returncode == 0 and "--list-robots" not in args:
        assert sorted(p.name for p in out.glob("*.png")) == [
            "joint_errors.png", "joints.png", "task_errors.png", "task_path.png",
            "torques.png"]
