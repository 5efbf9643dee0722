"""A law a user brings (--controller FILE.py:Class or module:Class): the manual's example run
(docs/controllers.md) through track.py and sweep.py, equal to the same law run from Python, and
every mistake in naming one answered by one line and exit status 2."""

import csv
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stack.cli.track import main as track_main
from stack.controllers import make_controller
from stack.controllers.registry import law
from stack.errors import InvalidArgument
from stack.scenario import Scenario, build, run
from stack.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
RUN = ("--space", "joint", "--duration", "3", "--no-plot", "--quiet")


def readme_law() -> str:
    """The example law file of docs/controllers.md's "Bring your own law"."""
    text = (ROOT / "docs" / "controllers.md").read_text()
    blocks = re.findall(r"```python\n(# my_law\.py.*?)```", text, flags=re.S)
    assert len(blocks) == 1, "docs/controllers.md shows one my_law.py"
    code = blocks[0]
    assert len(code.strip().splitlines()) <= 15
    return code


@pytest.fixture(scope="module")
def law_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("laws") / "my_law.py"
    path.write_text(readme_law())
    return path


def _import(path: Path):
    spec = importlib.util.spec_from_file_location("readme_my_law", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_readme_law_runs_through_track_py(law_file, tmp_path):
    out = tmp_path / "run"
    result = subprocess.run(  # with its plots and its HTML replay, as a built-in law's
        [sys.executable, str(ROOT / "scripts" / "track.py"), "--space", "joint", "--duration",
         "3", "--controller", f"{law_file}:JointPD", "--kp", "100", "--kd", "20", "--out",
         str(out), "--html", str(tmp_path / "replay.html")],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    for name in ("joints.png", "joint_errors.png", "torques.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert (tmp_path / "replay.html").stat().st_size > 100_000
    header = result.stdout.splitlines()[0]
    assert f"JointPD('two_link', kp=100, kd=20) [python] · your law from {law_file}:JointPD" in (
        header)
    logged = np.load(out / "log.npz")

    # the same law from Python: the class imported by hand, simulated on the same setup
    JointPD = _import(law_file).JointPD
    setup = build(Scenario(space="joint", duration=3.0, controller="pd-gravity", kp=100, kd=20))
    mine = JointPD(setup.robot, kp=100.0, kd=20.0)
    log = simulate(mine, setup.plant, setup.reference, setup.t, setup.q0, setup.v0,
                   integrator="rk4")
    np.testing.assert_array_equal(logged["q"], log.q)
    np.testing.assert_array_equal(logged["tau"], log.tau)
    # and it is the built-in PD + gravity, written the same way
    builtin, _ = run(Scenario(space="joint", duration=3.0, controller="pd-gravity", kp=100,
                              kd=20))
    np.testing.assert_allclose(log.q, builtin.q, rtol=0, atol=1e-12)

    import json
    summary = json.loads((out / "summary.json").read_text())
    source = summary["settings"]["controller_source"]
    assert source["file"] == str(law_file) and len(source["sha256"]) == 64
    assert summary["settings"]["controller"] == f"{law_file}:JointPD"
    assert summary["settings"]["backend"] == "python"


def test_the_readme_law_runs_through_sweep_py(law_file, tmp_path):
    out = tmp_path / "sweep"
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "sweep.py"), *RUN, "--controller",
         f"{law_file}:JointPD", "--kd", "20", "--grid", "kp=50:150:3", "--workers", "2",
         "--stability-samples", "1", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stderr
    with (out / "results.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["kp"]) for r in rows] == [50.0, 100.0, 150.0]
    for row in rows:
        log, _ = run(Scenario(space="joint", duration=3.0, controller=f"{law_file}:JointPD",
                              kp=float(row["kp"]), kd=20.0))
        assert float(row["joint_rms"]) == pytest.approx(log.metrics()["joint"]["rms"], rel=1e-12)
        assert row["linear_stable"] == "True" and not row["error"]


def test_a_module_path_works_too(law_file, tmp_path, monkeypatch):
    package = tmp_path / "mylaws"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "pd.py").write_text(law_file.read_text())
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = law("mylaws.pd:JointPD")
    assert spec.plugin == "mylaws.pd:JointPD" and spec.gain_flags == ("kp", "kd")
    assert not spec.kernel and not spec.batched
    log, setup = run(Scenario(space="joint", duration=1.0, controller="mylaws.pd:JointPD"))
    assert setup.controller.backend == "python"
    assert repr(setup.controller) == "JointPD('two_link', kp=50, kd=10)"


def test_a_user_law_has_no_kernel_to_ask_for(law_file, two_link):
    with pytest.raises(InvalidArgument, match="is a user's law without a compiled kernel"):
        make_controller(f"{law_file}:JointPD", two_link, backend="compiled")
    with pytest.raises(InvalidArgument, match="takes kp, kd; ki given"):
        make_controller(f"{law_file}:JointPD", two_link, ki=1.0)


BAD_LAWS = {
    "syntax.py": "def broken(:\n",
    "raises.py": "import numpy\nraise RuntimeError('no licence')\n",
    "plain.py": "class NotALaw:\n    pass\n\ndef function():\n    pass\n",
    "abstract.py": (
        "from stack.controllers import Controller\n\n"
        "class Half(Controller):\n    gain_names = ()\n"
    ),
    "badspace.py": (
        "from stack.controllers import Controller\n\n"
        "class Odd(Controller):\n    space = 'cartesian'\n\n"
        "    def compute(self, t, q, v, ref):\n        return q\n"
    ),
}


@pytest.mark.parametrize(
    "spec, words",
    [
        ("{dir}/missing.py:Law", "file '{dir}/missing.py' does not exist"),
        ("{dir}:Law", "is a folder"),
        ("{dir}/syntax.py:Law", "loading '{dir}/syntax.py' failed: SyntaxError"),
        ("{dir}/raises.py:Law", "RuntimeError: no licence (line 2)"),
        ("{dir}/plain.py:Missing", "has no 'Missing'; the controllers it defines: none"),
        ("{dir}/plain.py:NotALaw", "'NotALaw' is a class, not a subclass of"),
        ("{dir}/plain.py:function", "'function' is a function, not a subclass of"),
        ("{dir}/abstract.py:Half", "Half does not implement compute"),
        ("{dir}/badspace.py:Odd", "Odd.space is 'cartesian'; valid: joint, task"),
        ("{dir}/plain.py:", "names no class"),
        ("no_such_module_xyz:Law", "no module named 'no_such_module_xyz'"),
        ("stack.model.robot:Robot", "'Robot' is a class, not a subclass of"),
    ],
)
def test_naming_a_law_wrongly_is_one_line_and_exit_2(spec, words, tmp_path, capsys):
    for name, code in BAD_LAWS.items():
        (tmp_path / name).write_text(code)
    spec, words = spec.format(dir=tmp_path), words.format(dir=tmp_path)
    assert track_main([*RUN, "--controller", spec, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("track.py: error: controller "), err
    assert words in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()


# laws that load but go wrong when built or run: each is one line naming the file's line
HEADER = "import numpy as np\nfrom stack.controllers import Controller\n\n"
BROKEN_LAWS = {
    "ctor_raises": ("class Law(Controller):\n    def __init__(self, robot):\n"
                    "        super().__init__(robot)\n        raise KeyError('tip')\n\n"
                    "    def compute(self, t, q, v, ref):\n        return q\n",
                    "building Law failed: KeyError: 'tip' (line 7)"),
    "no_super": ("class Law(Controller):\n    def __init__(self, robot):\n"
                 "        self.robot = robot\n\n"
                 "    def compute(self, t, q, v, ref):\n        return q\n",
                 "Law.__init__ must call super().__init__(robot)"),
    "assigns_gain": ("class Law(Controller):\n    gain_names = ('kp',)\n\n"
                     "    def __init__(self, robot, kp=1.0):\n        super().__init__(robot)\n"
                     "        self.kp = kp\n\n"
                     "    def compute(self, t, q, v, ref):\n        return q\n",
                     "Law.kp is set with set_gains(kp=...)"),
    "unset_gain": ("class Law(Controller):\n    gain_names = ('kp',)\n\n"
                   "    def __init__(self, robot, kp=1.0):\n        super().__init__(robot)\n\n"
                   "    def compute(self, t, q, v, ref):\n        return q\n",
                   "must set its gains with set_gains(kp=...)"),
    "task_without_task": ("class Law(Controller):\n    space = 'task'\n"
                          "    gain_names = ('kp',)\n\n"
                          "    def __init__(self, robot, kp=1.0):\n"
                          "        super().__init__(robot)\n        self.set_gains(kp=kp)\n\n"
                          "    def compute(self, t, q, v, ref):\n        return q\n",
                          "built as Law(robot, task, gains...), but its __init__ takes "
                          "(robot, kp)"),
    "wrong_shape": ("class Law(Controller):\n    def compute(self, t, q, v, ref):\n"
                    "        return np.zeros(3)\n",
                    "command at t = 0 s is of shape (3,); expected 2 joint torques"),
    "returns_none": ("class Law(Controller):\n    def compute(self, t, q, v, ref):\n"
                     "        np.zeros(2)\n",
                     "command at t = 0 s is None; expected 2 joint torques"),
    "compute_raises": ("class Law(Controller):\n    def compute(self, t, q, v, ref):\n"
                       "        return q * undefined_gain\n",
                       "running Law failed: NameError: name 'undefined_gain' is not defined "
                       "(line 6)"),
    "exits": ("raise SystemExit(3)\n", "called exit(3)"),
}


@pytest.mark.parametrize("name", sorted(BROKEN_LAWS))
def test_a_law_that_fails_to_build_or_run_is_one_line_and_exit_2(name, tmp_path, capsys):
    code, words = BROKEN_LAWS[name]
    path = tmp_path / f"{name}.py"
    path.write_text(HEADER + code)
    out = tmp_path / "o"
    status = track_main([*RUN, "--controller", f"{path}:Law", "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert words in err, err
    assert not out.exists()


def test_a_file_without_a_class_and_an_unknown_name_say_what_to_give(capsys):
    assert track_main([*RUN, "--controller", "my_law.py"]) == 2
    assert "names a file but no class: give my_law.py:ClassName" in capsys.readouterr().err
    assert track_main([*RUN, "--controller", "pd-gravty"]) == 2
    err = capsys.readouterr().err
    assert "unknown controller 'pd-gravty'; valid controllers: adaptive-computed-torque, " in err
    assert err.rstrip().endswith("or a law of your own: FILE.py:Class")


def test_a_user_law_s_default_output_folder_is_a_plain_name(law_file, tmp_path):
    from stack.cli.args import default_out_dir

    out = default_out_dir(Scenario(controller=f"{law_file}:JointPD"), root=tmp_path)
    assert out.parent == tmp_path and out.name.endswith("-two_link-my_law.JointPD")
    out = default_out_dir(Scenario(controller="mylaws.pd:JointPD"), root=tmp_path)
    assert out.name.endswith("-two_link-mylaws.pd.JointPD")


def test_a_relative_law_path_is_made_absolute(law_file, monkeypatch):
    from stack.cli.args import scenario_from_args
    from stack.cli.track import build_parser

    monkeypatch.chdir(law_file.parent)
    args = build_parser().parse_args(["--controller", "my_law.py:JointPD"])
    assert scenario_from_args(args).controller == f"{law_file}:JointPD"


def test_a_sweep_does_not_resume_over_an_edited_law(law_file, tmp_path, capsys):
    from stack.cli.sweep import main as sweep_main

    path = tmp_path / "law.py"
    path.write_text(law_file.read_text())
    out = tmp_path / "sweep"
    argv = [*RUN, "--duration", "0.5", "--controller", f"{path}:JointPD", "--grid",
            "kp=50:60:2", "--workers", "1", "--stability-samples", "0", "--out", str(out)]
    assert sweep_main(argv) == 0
    assert sweep_main(argv) == 0  # unchanged: resumes (nothing left to run)
    path.write_text(path.read_text().replace("kp=50.0", "kp=51.0"))
    capsys.readouterr()
    assert sweep_main(argv) == 2
    assert "holds a different sweep" in capsys.readouterr().err
