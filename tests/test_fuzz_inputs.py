"""Fuzzing the inputs the second wave added (hypothesis): ``--waypoints`` strings and CSV files,
``identify.py --log`` folders, ``--controller FILE.py:Class`` laws and ``--interactive``
control messages. Whatever the case, the command answers with exit status 0, 1 (a divergence,
stated on its last line) or 2 (one line naming the problem), no traceback, and nothing
written half: a run's folder holds its whole log (summary.json last) or no log at all, an
identification's folder all of its outputs or none, and no ``.part`` file is left.

The cases go through the commands' ``main`` in-process (the function whose handler turns a
mistake into its one line), a few per family through the scripts in a subprocess, and the
control messages through :meth:`stack.live.page.Panel.poll`, the function that parses and
applies them, with one real ``--interactive`` run fed by a raw websocket client. They are
derived from a fixed seed (``derandomize``), so CI runs the same ones every time, and no
example database is written. At least :data:`CASES` in all (:data:`FAMILY_CASES`; the
fixture ``seen`` checks that each property ran on all of its cases).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stack.cli.identify import main as identify_main
from stack.cli.track import main as track_main
from stack.output.run_files import LOG_FILES

ROOT = Path(__file__).resolve().parents[1]
CASES = 300  # new cases in all, at least
FAMILY_CASES = {"waypoints": 110, "log": 90, "law": 90, "messages": 100}  # hypothesis's
assert sum(FAMILY_CASES.values()) >= CASES
FUZZ = dict(derandomize=True, database=None, deadline=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                   HealthCheck.function_scoped_fixture])
RUN = ["--duration", "0.2", "--no-plot", "--quiet"]


# ----------------------------------------------------------------- the checks of every case
def answer(main, args: list[str], folder: Path) -> tuple[int, str]:
    """``main(args)`` run in ``folder`` (a file written relative to the working folder would
    show there), its stdout and stderr captured: (exit status, stderr). An exception here is
    a traceback: the test fails."""
    err, cwd = io.StringIO(), os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = main(args)
            except SystemExit as exc:  # (argparse's usage error: the script exits so too)
                code = exc.code
    finally:
        os.chdir(cwd)
    return code, err.getvalue()


def check_answer(code: int, err: str, prog: str) -> None:
    """Exit 0, 1 (the divergence stated on the last line) or 2 (one line naming it)."""
    assert code in (0, 1, 2), (code, err)
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), err
    if code == 1:
        assert lines and "diverged at t = " in lines[-1], err


def check_whole(folder: Path, files, complete: bool) -> None:
    """``folder`` holds every one of ``files`` (``complete``) or none of them, and no
    ``.part`` file (what a cut write leaves)."""
    found = [name for name in files if (folder / name).exists()]
    assert found == (list(files) if complete else []), (found, complete)
    if folder.exists():
        assert not [p.name for p in folder.iterdir() if p.name.endswith(".part")]


@pytest.fixture(scope="module")
def seen():
    """Per family, how many cases ended with each exit status; checked once the module is
    done: every property ran on every case asked for, and cases that went through (exit 0)
    are among them."""
    counts: dict = {}
    yield counts
    for family, exits in counts.items():
        if family in FAMILY_CASES:
            assert sum(exits.values()) >= FAMILY_CASES[family], (family, exits)
            assert exits.get(0, 0) >= 5, (family, exits)


def counted(seen: dict, family: str, code: int) -> None:
    exits = seen.setdefault(family, {})
    exits[code] = exits.get(code, 0) + 1


# ----------------------------------------------------------------- --waypoints
NUMBERS = ["0", "0.1", "-0.3", "0.25", "1", "-1.2", "2", "nan", "NaN", "inf", "-inf", "1e308",
           "-1e308", "1e400", "1e-320", "-0", "abc", "1,5", "0x10", "1_0", "+.5", "1e", "٣",
           "", " "]
SEPARATORS = [",", ",", " ", ", ", "\t", ",,"]


@st.composite
def waypoint_rows(draw, space: str):
    """Rows of cells, most of them good (2 numbers near a reachable point), some ragged,
    empty, or holding one of :data:`NUMBERS`."""
    centre = (0.5, 0.3) if space == "task" else (0.0, 0.0)
    rows = []
    for _ in range(draw(st.sampled_from([2, 2, 3, 4, 5, 0, 1, 6]))):
        cells = []
        for k in range(draw(st.sampled_from([2, 2, 2, 2, 2, 1, 3, 0]))):
            if draw(st.integers(0, 7)) == 0:
                cells.append(draw(st.sampled_from(NUMBERS)))
            else:
                cells.append(f"{centre[min(k, 1)] + draw(st.floats(-0.3, 0.3)):.4g}")
        rows.append(draw(st.sampled_from(SEPARATORS)).join(cells))
    return rows


@st.composite
def waypoint_case(draw):
    form = draw(st.sampled_from(["string", "string", "csv", "csv-header", "csv-crlf",
                                 "huge"]))
    space = draw(st.sampled_from(["joint", "joint", "task"]))
    timing = draw(st.sampled_from([None, "toppra", "ruckig", "fixed"]))
    if form == "huge":  # many rows: a smooth path, a repeated point, or one cell too many
        n = draw(st.sampled_from([1_000, 10_001, 200_000]))
        kind = draw(st.sampled_from(["smooth", "repeated", "ragged", "nan"]))
        return form, n, kind, space, timing, None
    rows = draw(waypoint_rows(space))
    return form, rows, None, space, timing, draw(st.sampled_from([None, "="]))


def _huge_csv(path: Path, n: int, kind: str, space: str) -> None:
    s = np.linspace(0.0, 1.0, n)[:, None]
    rows = (np.array([0.5, 0.3]) + 0.1 * np.c_[np.cos(3 * s), np.sin(3 * s)] if space == "task"
            else np.c_[0.3 * s, -0.2 * s])
    lines = [f"{a:.9g},{b:.9g}" for a, b in rows]
    if kind == "repeated":
        lines[n // 2] = lines[n // 2 - 1]
    elif kind == "ragged":
        lines[n - 2] += ",0.1"
    elif kind == "nan":
        lines[n // 3] = "nan,0"
    path.write_text("\n".join(lines) + "\n")


@settings(max_examples=FAMILY_CASES["waypoints"], **FUZZ)
@given(case=waypoint_case())
def test_any_waypoints_get_a_clean_answer(case, seen):
    form, rows, kind, space, timing, glued = case
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        if form == "string":
            text = ";".join(rows)
        else:
            text = str(folder / "points.csv")
            if form == "huge":
                _huge_csv(folder / "points.csv", rows, kind, space)
            else:
                header = ["q1,q2"] if form == "csv-header" else []
                newline = "\r\n" if form == "csv-crlf" else "\n"
                (folder / "points.csv").write_text(newline.join(header + rows) + newline)
        if not text:
            text = " "  # (an empty argument: argparse's own usage error, not ours)
        out = folder / "out"
        flag = ["--waypoints", text] if glued is None else [f"--waypoints={text}"]
        args = ["--space", space, "--trajectory", "waypoints", *flag, *RUN, "--out", str(out)]
        if timing is not None:
            args += ["--timing", timing]
        code, err = answer(track_main, args, folder)
        check_answer(code, err, "track.py")
        check_whole(out, LOG_FILES, complete=code in (0, 1))
        written = {p.name for p in folder.iterdir()}
        assert written <= {"points.csv", "out"}, written
        if "expected one argument" in err:  # argparse read "-0.3,0;..." as a flag: say so
            assert glued is None and "written --waypoints=VALUE" in err, err
        if form == "huge" and rows > 10_000:
            assert code == 2 and "more than 10000 waypoints" in err, err
    counted(seen, "waypoints", code)


def test_a_waypoint_row_is_named_in_its_error(tmp_path):
    code, err = answer(track_main, ["--space", "joint", "--trajectory", "waypoints",
                                    "--waypoints", "0,0;,,;0.2,0.2", *RUN], tmp_path)
    assert code == 2 and err == ("track.py: error: --waypoints: waypoint 2: empty number "
                                 "list\n"), err
    csv = tmp_path / "w.csv"
    csv.write_text("q1,q2\n0,0\n0.1,0.1\n")
    code, err = answer(track_main, ["--space", "joint", "--trajectory", "waypoints",
                                    "--waypoints", str(csv), *RUN], tmp_path)
    assert code == 2 and err.startswith("track.py: error: --waypoints: waypoint 1: "
                                        "malformed number(s) 'q1,q2"), err



# ----------------------------------------------------------------- identify.py --log
ID_OUTPUTS = ("identified.urdf", "parameters.csv", "report.json")  # (--no-plot)
LOG_RUNS = {  # the runs whose logs are mutated: track.py flags
    "torque": ["--space", "joint", "--duration", "3"],
    "kinematic": ["--space", "joint", "--controller", "kinematic-p", "--duration", "3"],
    "thinned": ["--space", "joint", "--duration", "3", "--log-every", "5"],
    "ur5": ["--robot", "ur5", "--space", "joint", "--duration", "3"],  # another arm's
}
ARRAY_OPS = ["drop", "nan", "inf", "1e308", "1-D", "3-D", "short", "empty", "str", "object",
             "complex", "int", "transpose", "zero"]
FILE_OPS = ["truncate", "garbage", "empty", "npy", "zip-text", "folder", "compressed",
            "pickle"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """The arrays of each LOG_RUNS run's log.npz."""
    folder = tmp_path_factory.mktemp("logs")
    out = {}
    for name, flags in LOG_RUNS.items():
        code, err = answer(track_main, [*flags, "--no-plot", "--quiet", "--out",
                                        str(folder / name)], folder)
        assert code == 0, err
        with np.load(folder / name / "log.npz") as data:
            out[name] = {k: data[k] for k in data.files}
    return out


def _mutated(arrays: dict, key: str, op: str, rng) -> None:
    """Apply ``op`` to ``arrays[key]`` in place (a key the log lacks is added)."""
    a = arrays.get(key, np.zeros(3))
    if op == "drop":
        arrays.pop(key, None)
        return
    if op in ("nan", "inf", "1e308") and a.dtype.kind == "f" and a.size:
        a = a.copy()
        a.flat[rng.integers(a.size)] = {"nan": np.nan, "inf": -np.inf, "1e308": 1e308}[op]
    else:
        a = {"1-D": lambda: a.reshape(-1),
             "3-D": lambda: a[None],
             "short": lambda: a[: max(0, len(a) - 7)] if a.ndim else a,
             "empty": lambda: np.zeros((0,) + a.shape[1:]),
             "str": lambda: np.full(a.shape, "x"),
             "object": lambda: np.array([{"a": 1}] * max(1, a.size), dtype=object),
             "complex": lambda: a.astype(complex) if a.dtype.kind in "fc" else a,
             "int": lambda: a.astype(np.int64) if a.dtype.kind == "f" else a,
             "transpose": lambda: a.T,
             "zero": lambda: np.zeros_like(a)}.get(op, lambda: a)()
    arrays[key] = a


def _write_log(path: Path, arrays: dict, file_op: str | None, cut: float) -> None:
    import pickle
    import zipfile

    path.parent.mkdir(parents=True, exist_ok=True)
    if file_op == "folder":
        path.mkdir()
        return
    if file_op == "npy":
        np.save(path.parent / "x.npy", arrays.get("q", np.zeros(3)))
        (path.parent / "x.npy").rename(path)
        return
    if file_op == "zip-text":
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("t.npy", "not an array")
        return
    if file_op == "pickle":
        path.write_bytes(pickle.dumps(arrays))
        return
    with open(path, "wb") as f:
        (np.savez_compressed if file_op == "compressed" else np.savez)(f, **arrays)
    if file_op in ("truncate", "garbage", "empty"):
        data = path.read_bytes()
        data = {"truncate": data[: int(cut * len(data))], "empty": b"",
                "garbage": bytes(reversed(data[:4096]))}[file_op]
        path.write_bytes(data)


@st.composite
def log_case(draw):
    run = draw(st.sampled_from(["torque", "torque", "torque", "kinematic", "thinned", "ur5"]))
    file_op = draw(st.sampled_from([None] * 6 + FILE_OPS))
    ops = draw(st.lists(st.tuples(st.sampled_from(["t", "q", "tau", "dt", "settings", "v"]),
                                  st.sampled_from(ARRAY_OPS)), max_size=2))
    if draw(st.integers(0, 2)) == 0:
        ops = []  # (a third of the cases: the log as the run wrote it, or cut to n rows)
    rows = draw(st.sampled_from([None] * 4 + [0, 1, 2, 50, 99, 100, 150, 200]))
    return run, file_op, ops, rows, draw(st.floats(0.0, 1.0)), draw(st.integers(0, 2**32))


def _strict_json(text: str):
    def refuse(name):
        raise AssertionError(f"{name} in report.json: not JSON")

    return json.loads(text, parse_constant=refuse)


@settings(max_examples=FAMILY_CASES["log"], **FUZZ)
@given(case=log_case())
def test_any_log_folder_gets_a_clean_answer(case, logs, seen):
    run, file_op, ops, rows, cut, seed = case
    rng = np.random.default_rng(seed)
    arrays = dict(logs[run])
    if rows is not None:
        n = len(arrays["t"])
        arrays = {k: (v[:rows] if v.ndim and len(v) == n else v) for k, v in arrays.items()}
    for key, op in ops:
        _mutated(arrays, key, op, rng)
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        _write_log(folder / "run" / "log.npz", arrays, file_op, cut)
        out = folder / "id"
        code, err = answer(identify_main, ["--robot", "two_link", "--log", str(folder / "run"),
                                           "--out", str(out), "--no-plot", "--quiet"], folder)
        check_answer(code, err, "identify.py")
        assert code in (0, 2), err  # (no run here to diverge)
        check_whole(out, ID_OUTPUTS, complete=code == 0)
        if code == 0:
            report = _strict_json((out / "report.json").read_text())
            assert report["heldout_torque_rms"]["samples"] > 0
        assert {p.name for p in folder.iterdir()} <= {"run", "id"}
        if file_op is None and not ops and rows is None and run == "torque":
            assert code == 0, err  # the run as written identifies
    counted(seen, "log", code)



# ----------------------------------------------------------------- --controller FILE.py:Class
LAW_HEAD = "import sys\nimport numpy as np\nfrom stack.controllers import Controller\n\n"
INITS = {  # the law's __init__ (None: the base's)
    "base": None,
    "gains": ("    def __init__(self, robot, kp=1.0):\n        super().__init__(robot)\n"
              "        self.set_gains(kp=kp)\n"),
    "task": ("    def __init__(self, robot, task, kp=1.0):\n        super().__init__(robot)\n"
             "        self.task = task\n        self.set_gains(kp=kp)\n"),
    "no robot": "    def __init__(self):\n        pass\n",
    "no super": "    def __init__(self, robot):\n        self.robot = robot\n",
    "raises": "    def __init__(self, robot):\n        super().__init__(robot)\n        1 / 0\n",
    "no gains": "    def __init__(self, robot, kp=1.0):\n        super().__init__(robot)\n",
}
GAIN_NAMES = {"base": "()", "gains": "('kp',)", "task": "('kp',)", "no robot": "()",
              "no super": "()", "raises": "()", "no gains": "('kp',)"}
COMMANDS = {  # what compute returns from t >= T on (a PD law before)
    "pd": "u",
    "nan": "np.full_like(u, np.nan)",
    "inf": "np.full_like(u, np.inf)",
    "1e308": "np.full_like(u, 1e308)",
    "1e12": "np.full_like(u, 1e12)",
    "long": "np.zeros(len(q) + 1)",
    "scalar": "0.0",
    "2-D": "np.zeros((len(q), len(q)))",
    "empty": "np.zeros(0)",
    "none": "None",
    "list": "[0.0] * len(q)",
    "string": "'ab'",
    "complex": "u + 1j",
    "object": "np.array([object()] * len(q))",
    "int": "np.zeros(len(q), dtype=int)",
    "raises": "{}['missing']",
    "exits": "sys.exit(0)",
    "recursion": "self.compute(t, q, v, ref)",
}


@st.composite
def law_case(draw):
    init = draw(st.sampled_from(["base"] * 6 + ["gains"] * 2 + sorted(INITS)))
    command = draw(st.sampled_from(["pd"] * 4 + ["nan", "inf", "1e12"] + sorted(COMMANDS)))
    when = draw(st.sampled_from([0.0, 0.05, 0.15]))
    kind = draw(st.sampled_from(["torque"] * 3 + ["velocity"]))
    space = draw(st.sampled_from(["joint"] * 6 + ["task", "bogus"]))
    breakage = draw(st.sampled_from([None] * 16 + ["syntax", "null byte", "latin-1", "empty",
                                                  "signature", "not a law", "wrong class",
                                                  "no class"]))
    return init, command, when, kind, space, breakage


def _law_source(init, command, when, kind, space, breakage) -> bytes:
    pd = ("        e = ref.q - q\n        u = 20.0 * e + 5.0 * (ref.v - v) if self.command == "
          "'torque' else 2.0 * e\n")
    body = [f"class Law({'object' if breakage == 'not a law' else 'Controller'}):\n",
            f"    command = {kind!r}\n    space = {space!r}\n",
            f"    gain_names = {GAIN_NAMES[init]}\n\n", INITS[init] or "", "\n",
            "    def compute(self, t, q, v, ref):\n" if breakage != "signature" else
            "    def compute(self, t, q):\n        v, ref = q, None\n",
            pd, f"        if t >= {when}:\n            return {COMMANDS[command]}\n",
            "        return u\n"]
    text = LAW_HEAD + "".join(body)
    if breakage == "syntax":
        text = text.replace("def compute(self, t, q, v, ref):", "def compute(self, t, q, v, ref)")
    if breakage == "null byte":
        text = text.replace("return u", "return u\0")
    if breakage == "empty":
        text = ""
    data = text.encode()
    if breakage == "latin-1":
        data = data.replace(b"# ", b"# \xe9").replace(b"class Law", b"# \xe9\nclass Law")
    return data


@settings(max_examples=FAMILY_CASES["law"], **FUZZ)
@given(case=law_case())
def test_any_law_file_gets_a_clean_answer(case, seen):
    init, command, when, kind, space, breakage = case
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        law = folder / "my_law.py"
        law.write_bytes(_law_source(*case))
        spec = {"wrong class": f"{law}:Lwa", "no class": f"{law}"}.get(breakage, f"{law}:Law")
        out = folder / "out"
        args = ["--space", "task" if init == "task" else "joint", "--controller", spec, *RUN,
                "--out", str(out)]
        code, err = answer(track_main, args, folder)
        check_answer(code, err, "track.py")
        check_whole(out, LOG_FILES, complete=code in (0, 1))
        assert {p.name for p in folder.iterdir()} <= {"my_law.py", "out", "__pycache__"}
        if code == 2:
            assert "controller " in err or "command" in err, err  # the law is what it names
        if code == 1:  # the partial log: every step up to the divergence, none after it
            summary = json.loads((out / "summary.json").read_text())
            assert summary["divergence"]["time"] >= when - 1e-9, summary["divergence"]
    counted(seen, "law", code)



@pytest.mark.parametrize("command, returned, words", [
    ("velocity", "[0.0, 0.0]", "a list; expected 2 joint velocities"),
    ("torque", "np.array([object(), object()])", "an array of object values; expected 2"),
])
def test_a_command_of_the_right_length_but_no_float_array_is_named(command, returned, words,
                                                                   tmp_path):
    """(The loop does not check a command that works: these are the ones that fail.)"""
    law = tmp_path / "law.py"
    law.write_text("import numpy as np\nfrom stack.controllers import Controller\n\n"
                   f"class Law(Controller):\n    command = {command!r}\n\n"
                   "    def compute(self, t, q, v, ref):\n"
                   f"        return {returned}\n")
    code, err = answer(track_main, ["--space", "joint", "--controller", f"{law}:Law", *RUN,
                                    "--out", str(tmp_path / "out")], tmp_path)
    assert code == 2 and err.startswith("track.py: error: the controller's command at t = 0 s "
                                        f"is {words}"), err
    assert err.strip().endswith("a numpy array of shape (2,)") and err.count("\n") == 1, err


# ----------------------------------------------------------------- --interactive messages
class Window:
    """The page's side as :meth:`Panel.poll` sees it: the messages the server queued (each
    a JSON object whose ``type`` is ``control``, as its websocket handler keeps them), passed
    through JSON as the server hands them over."""

    def __init__(self):
        self.queued: list = []
        self.sent: list = []

    def send_control(self, command: dict) -> None:
        json.dumps(command, allow_nan=False)  # (what the page gets is JSON)
        self.sent.append(command)

    def events(self) -> list:
        queued, self.queued = self.queued, []
        return json.loads(json.dumps(queued))


JSON_VALUES = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10**400, 10**400),
              st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8)),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner,
                                                               max_size=3),
    max_leaves=6)


@st.composite
def control_message(draw, names: list[str]):
    name = draw(st.one_of(st.sampled_from(names), st.sampled_from(names),
                          st.sampled_from(["target z [m]", "kp ", "", "ki", "PUSH"]),
                          JSON_VALUES))
    value = draw(st.one_of(st.floats(-1.0, 1.0), st.floats(0.1, 100.0),
                           st.sampled_from([0.0, -1.0, 1e3, 1e308, -1e308, float("nan"),
                                            float("inf"), 10**400]), JSON_VALUES))
    message = {"type": "control", "name": name, "value": value, "received": time.time()}
    for key in draw(st.lists(st.sampled_from(["name", "value", "received"]), max_size=1)):
        del message[key]
    return message


SESSIONS = {"task": dict(space="task"), "joint": dict(space="joint"),
            "kinematic": dict(space="task", controller="resolved-rate")}


@st.composite
def message_case(draw):
    kind = draw(st.sampled_from(sorted(SESSIONS)))
    names = ["target X [m]", "target Y [m]", "link1_to_link2 [rad]", "kp", "kd", "push",
             "pause / resume", "reset"]
    batches = draw(st.lists(st.lists(control_message(names), max_size=12), min_size=1,
                            max_size=4))
    return kind, batches


def _live_session(kind: str):
    from stack.live.page import Panel
    from stack.live.session import LiveSession
    from stack.scenario import Scenario, build

    session = LiveSession(build(Scenario(robot="two_link", duration=0.5, **SESSIONS[kind])))
    window = Window()
    panel = Panel(session, window)
    panel.build()
    return session, window, panel


def _check_session(session, panel, tmp: Path) -> None:
    """What the messages left: a finite target inside the limits, positive finite gains, an
    event for each, and a session that steps on and saves whole."""
    assert np.all(np.isfinite(session.target))
    q_target = session.reference.q_target
    assert not len(session.limits.outside(q_target))
    for gain in session.controller.gain_names:
        diagonal = np.diag(getattr(session.controller, gain))
        assert np.all(np.isfinite(diagonal)) and np.all(diagonal > 0)
    for event in session.events:
        assert isinstance(event.accepted, bool) and isinstance(event.note, str)
    if session.paused:
        session.resume()
    session.advance_to(session.t + 0.05)
    log = session.log({"stopped_by": "duration"})
    log.save(tmp)
    summary = _strict_json((tmp / "summary.json").read_text())
    assert len(summary["interactive"]["events"]) == len(session.events)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # (IK of a target at 1e308 m)
@settings(max_examples=FAMILY_CASES["messages"], **FUZZ)
@given(case=message_case())
def test_any_control_messages_get_a_clean_answer(case, seen):
    """Each poll applies what it can, refuses the rest as events, and never raises."""
    kind, batches = case
    session, window, panel = _live_session(kind)
    applied = 0
    for batch in batches:
        window.queued = batch
        done = panel.poll()
        applied += len(done)
        # one event per message of a known control; an unknown one is a refused event too
        assert len(done) == len(batch), (batch, [e for e, _ in done])
        session.advance_to(session.t + 0.02)
    with tempfile.TemporaryDirectory() as folder:
        _check_session(session, panel, Path(folder))
    counted(seen, "messages", 0)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_ten_thousand_messages_in_a_frame_cost_one_inverse_kinematics(monkeypatch, tmp_path,
                                                                       seen):
    """10⁴ target moves in one frame (a page sends one per slider event): one IK, the last
    value of each coordinate taken, the others refused as superseded, and a reset among
    them drops those before it. (10⁴ unreachable targets took 41 ms of IK each: a run
    frozen for 7 minutes.)"""
    session, window, panel = _live_session("task")
    calls = {"ik": 0}
    ik = session._ik

    def counting(x):
        calls["ik"] += 1
        return ik(x)

    monkeypatch.setattr(session, "_ik", counting)
    rng = np.random.default_rng(5)
    xs = rng.uniform(-2.0, 2.0, 10_000)
    xs[-1] = 0.6  # reachable with Y as it is
    window.queued = [{"type": "control", "name": "target X [m]", "value": float(x),
                      "received": 0.0} for x in xs]
    done = panel.poll()
    assert calls["ik"] == 1 and len(done) == 10_000
    assert sum(e.accepted for e, _ in done) == 1 and done[-1][0].accepted
    assert session.target[0] == 0.6
    assert all(e.note.startswith("superseded by a later one") for e, _ in done[:-1])
    window.queued = ([{"type": "control", "name": "target Y [m]", "value": 0.1}] * 5_000
                     + [{"type": "control", "name": "reset"}]
                     + [{"type": "control", "name": "kp", "value": 8.0}] * 5_000)
    done = panel.poll()
    assert calls["ik"] == 1 and len(done) == 10_001
    assert np.array_equal(session.target, session.home_target())  # the reset came after
    assert sum(e.note == "superseded by a reset" for e, _ in done) == 5_000
    assert session.gain("kp") == 8.0
    _check_session(session, panel, tmp_path)
    counted(seen, "messages", 0)


def test_a_real_interactive_run_takes_malformed_and_10_000_messages(tmp_path, seen):
    """``track.py --interactive`` and a raw websocket client (the page's Host and Origin):
    malformed JSON and messages of no control first (dropped by the server, which then
    closes that websocket), then, on a second one, unknown names, non-finite and
    out-of-range values and 10⁴ messages at once. The run ends when the client leaves (its
    page closed), exit 0, no traceback; its summary records one event per control message
    the server queued, and its targets and gains stay finite."""
    from tests.test_viewer_hosts import connect, frame, upgrade

    out = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "scripts" / "track.py"), "--interactive", "--duration",
           "60", "--out", str(out), "--no-plot"]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)
    rng = np.random.default_rng(3)
    junk = [b"{", b"not json", b'{"type": "image"}', b"[1, 2]", b'"control"', b"\xff\xfe"]
    hostile = [b'{"type": "control"}', b'{"type": "control", "name": null, "value": null}',
               b'{"type": "control", "name": "kp", "value": NaN}',
               b'{"type": "control", "name": "kd", "value": -Infinity}',
               b'{"type": "control", "name": "target X [m]", "value": 1e999}',
               b'{"type": "control", "name": "target Y [m]", "value": "abc"}',
               b'{"type": "control", "name": ["kp"], "value": 1}',
               b'{"type": "control", "name": "no such", "value": 1}',
               b'{"type": "control", "name": "kp", "value": ' + b"9" * 400 + b"}",
               b'{"type": "control", "name": "push", "value": {"a": [1]}}']
    flood = [json.dumps({"type": "control", "name": name, "value": float(x)}).encode()
             for name, x in zip(rng.choice(["target X [m]", "target Y [m]", "kp", "kd"],
                                           10_000), rng.uniform(-3.0, 30.0, 10_000))]
    queued = len(hostile) + len(flood)  # (JSON objects of type "control": all queued)
    try:
        line = proc.stdout.readline()
        found = re.search(r"http://127\.0\.0\.1:(\d+)/static/", line)
        assert found, (line, proc.stderr.read() if proc.poll() is not None else "")
        port = int(found.group(1))
        host = f"127.0.0.1:{port}"
        with connect(port) as sock:  # junk: dropped, and (meshcat's handler) the connection
            assert upgrade(sock, host, f"http://{host}")[0] == 101
            sock.sendall(b"".join(frame(m) for m in junk))
            while sock.recv(65536):  # until the server closes it
                pass
        with connect(port) as sock:
            assert upgrade(sock, host, f"http://{host}")[0] == 101
            sock.sendall(b"".join(frame(m) for m in hostile + flood))
            sock.sendall(frame(b"", opcode=0x8))  # close: the page has gone
            while sock.recv(65536):  # (until the server has read all and closed: a socket
                pass  # closed with data unread would reset the connection, losing the rest)
        code = proc.wait(120)
        stdout, stderr = proc.stdout.read(), proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert code == 0 and "Traceback" not in stderr, stderr
    assert "ended by page closed" in stdout, stdout
    record = _strict_json((out / "summary.json").read_text())["interactive"]
    assert len(record["events"]) == queued
    with np.load(out / "log.npz") as log:
        assert np.all(np.isfinite(log["target"])) and np.all(log["kp"] > 0)
    check_whole(out, LOG_FILES, complete=True)
    counted(seen, "messages", code)


# ----------------------------------------------------------------- a few through the scripts
LAW_NAN = ("import numpy as np\nfrom stack.controllers import Controller\n\n"
           "class Law(Controller):\n    def compute(self, t, q, v, ref):\n"
           "        return np.full_like(q, np.nan) if t >= 0.1 else 10.0 * (ref.q - q)\n")
LAW_RAISES = LAW_NAN.replace("np.full_like(q, np.nan)", "{}['gain']")


@pytest.mark.parametrize("script, args, status, words", [
    ("track.py", ["--space", "joint", "--trajectory", "waypoints", "--waypoints", "-0.3,0;0,0"],
     2, "a value starting with '-' is written --waypoints=VALUE"),
    ("track.py", ["--space", "joint", "--trajectory", "waypoints",
                  "--waypoints=-0.3,0;0.1,0.2"], 0, ""),
    ("track.py", ["--space", "joint", "--trajectory", "waypoints", "--waypoints", "{csv}"],
     2, "waypoints must be finite numbers"),
    ("identify.py", ["--robot", "two_link", "--log", "{cut}"], 2, "cannot read its log.npz"),
    ("identify.py", ["--robot", "two_link", "--log", "{kinematic}"], 2, "is a kinematic run"),
    ("track.py", ["--space", "joint", "--controller", "{nan}:Law"], 1,
     "simulation diverged at t = 0.1 s: torque command is NaN"),
    ("track.py", ["--space", "joint", "--controller", "{raises}:Law"], 2,
     "running Law failed: KeyError: 'gain' (line 6)"),
])
def test_the_scripts_answer_alike(script, args, status, words, tmp_path, logs, seen):
    (tmp_path / "w.csv").write_text("0,0\nnan,0.1\n0.2,0.2\n")
    (tmp_path / "nan.py").write_text(LAW_NAN)
    (tmp_path / "raises.py").write_text(LAW_RAISES)
    (tmp_path / "cut").mkdir()
    with open(tmp_path / "cut" / "log.npz", "wb") as f:
        np.savez(f, **logs["torque"])
    data = (tmp_path / "cut" / "log.npz").read_bytes()
    (tmp_path / "cut" / "log.npz").write_bytes(data[: len(data) // 3])
    (tmp_path / "kinematic").mkdir()
    with open(tmp_path / "kinematic" / "log.npz", "wb") as f:
        np.savez(f, **logs["kinematic"])
    names = {"csv": tmp_path / "w.csv", "nan": tmp_path / "nan.py", "cut": tmp_path / "cut",
             "raises": tmp_path / "raises.py", "kinematic": tmp_path / "kinematic"}
    out = tmp_path / "out"
    args = [a.format(**names) for a in args] + ["--out", str(out), "--no-plot", "--quiet"]
    if script == "track.py":
        args += ["--duration", "0.3"]
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / script), *args],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    check_answer(r.returncode, r.stderr, script)
    assert r.returncode == status and words in r.stderr, r.stderr
    if script == "track.py":
        check_whole(out, LOG_FILES, complete=status in (0, 1))
    else:
        check_whole(out, ID_OUTPUTS, complete=False)
    counted(seen, "scripts", r.returncode)
