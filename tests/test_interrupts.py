"""Interruptions and the outputs' safety: SIGINT and SIGTERM during a run keep the steps done
(a partial log, a summary.json marked interrupted, one line, exit 130 / 143), files are
written whole or not at all, an earlier run is not replaced without --overwrite, and a folder
that cannot be written is one line and exit 2 before anything runs."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import signal_when_ready

from stack.cli.track import main
from stack.output import atomic, interrupts
from stack.output.log import RunLog

ROOT = Path(__file__).resolve().parents[1]
TRACK = ROOT / "scripts" / "track.py"
RUN = ["--space", "joint", "--duration", "1", "--no-plot", "--quiet"]

# a joint PD law that marks, once, that the loop has passed t = 0.5 s (a test then signals)
MARKED_LAW = """\
import os
import pinocchio as pin
from stack.controllers import Controller

class Marked(Controller):
    gain_names = ()

    def compute(self, t, q, v, ref):
        if t >= 0.5 and not os.path.exists({mark!r}):
            open({mark!r}, "w").close()
        e = pin.difference(self.model, q, ref.q)
        return 100.0 * e + 20.0 * (ref.v - v) + pin.computeGeneralizedGravity(
            self.model, self.data, q)
"""


def _signal_mid_run(tmp_path, signum, extra=()):
    mark = tmp_path / "mark"
    law = tmp_path / "marked.py"
    law.write_text(MARKED_LAW.format(mark=str(mark)))
    out = tmp_path / "run"
    cmd = [sys.executable, str(TRACK), "--space", "joint", "--duration", "100000",
           "--controller", f"{law}:Marked", "--out", str(out), *extra]
    code, stdout, stderr, ready = signal_when_ready(cmd, mark.exists, signum)
    assert ready, "the run did not reach t = 0.5 s"
    return code, stdout, stderr, out


@pytest.mark.parametrize("signum, status, name", [(signal.SIGINT, 130, "SIGINT"),
                                                   (signal.SIGTERM, 143, "SIGTERM")])
def test_a_signal_mid_run_saves_the_steps_done(tmp_path, signum, status, name):
    code, stdout, stderr, out = _signal_mid_run(tmp_path, signum)
    assert code == status, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert lines[0].startswith(f"track.py: interrupted ({name}) at t = ")
    assert lines[0].endswith(f"of 100000 s; partial log in {out}")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    reached = summary["interruption"]["time"]
    assert summary["interruption"] == {"time": reached, "duration": 100000.0, "signal": name}
    # the mark is made inside the step at t = 0.5 s: a signal that lands in that same step
    # stops the run before its row, so the last whole row can be the one at 0.49 s
    assert 0.49 - 1e-9 <= reached < 100000.0
    assert f"at t = {reached:.6g} s" in lines[0]
    # the CSV is whole: one row per step up to the time reached, every value finite
    table = np.loadtxt(out / "log.csv", delimiter=",", skiprows=1)
    assert table.shape[0] == summary["steps"] == round(reached / 0.01) + 1
    assert table[-1, 0] == pytest.approx(reached) and np.isfinite(table).all()
    assert np.array_equal(np.load(out / "log.npz")["t"], table[:, 0])
    assert not list(out.glob("*.png"))  # no plots of an interrupted run
    assert not list(out.glob(".*.part"))


def _ignoring_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_the_sigint_test_passes_when_launched_with_sigint_ignored():
    """The test command launched as a background job of a non-interactive shell, ``nohup`` or
    some CI runners launch it: SIGINT ignored, which every child inherits. The SIGINT case
    above still interrupts its child, as the test starts it with SIGINT at its default
    (conftest.default_sigint; test_sweep's and test_interactive_browser's SIGINT tests start
    theirs the same way), while the program itself keeps an inherited "ignore"."""
    probe = subprocess.run(  # the launch does ignore SIGINT, down to a child of a child
        [sys.executable, "-c", "import signal, subprocess, sys; sys.exit(subprocess.call("
         "[sys.executable, '-c', 'import signal; print(signal.getsignal(signal.SIGINT) is "
         "signal.SIG_IGN)']))"], preexec_fn=_ignoring_sigint, capture_output=True, text=True)
    assert probe.stdout.strip() == "True", probe
    inner = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(Path(__file__)),
         "-k", "test_a_signal_mid_run_saves_the_steps_done and SIGINT"],
        preexec_fn=_ignoring_sigint, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert inner.returncode == 0 and "1 passed" in inner.stdout, inner.stdout[-3000:]


def test_an_interrupt_in_process_saves_the_partial_log(tmp_path, capsys, monkeypatch):
    import stack.sim.integrators as integrators

    calls = {"n": 0}
    step = integrators.STEPS["rk4"]

    def interrupted_at_step_150(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 150:
            raise interrupts.Terminated()  # as SIGTERM's handler raises it
        return step(*args, **kwargs)

    monkeypatch.setitem(integrators.STEPS, "rk4", interrupted_at_step_150)
    out = tmp_path / "run"
    assert main([*RUN, "--duration", "5", "--out", str(out)]) == 143
    err = capsys.readouterr().err
    # the 150th step (t = 1.49 → 1.50) was cut: the 149 rows before it are whole
    assert err == f"track.py: interrupted (SIGTERM) at t = 1.48 s of 5 s; partial log in {out}\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 149 and summary["interruption"]["time"] == pytest.approx(1.48)
    assert len(np.load(out / "log.npz")["t"]) == 149


def test_an_interrupt_before_the_run_is_one_line(tmp_path, capsys, monkeypatch):
    import stack.cli.track as track

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(track, "build", interrupted)
    assert main([*RUN, "--out", str(tmp_path / "run")]) == 130
    assert capsys.readouterr().err == (
        "track.py: interrupted (SIGINT) before the run started; nothing written\n")
    assert not (tmp_path / "run").exists()


def test_a_signal_while_saving_waits_for_the_save(tmp_path):
    """deferred(): the save finishes, then the signal is raised."""
    path = tmp_path / "x.txt"
    with pytest.raises(interrupts.Terminated):
        with interrupts.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            atomic.write_text(path, "whole")
    assert path.read_text() == "whole"
    assert signal.getsignal(signal.SIGTERM) is not None  # restored


def test_a_write_cut_short_leaves_no_file_under_the_real_name(tmp_path):
    path = tmp_path / "log.csv"
    with pytest.raises(KeyboardInterrupt):
        with atomic.atomic_path(path) as tmp:
            tmp.write_text("half a ro")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_files_keep_the_umask_mode(tmp_path):
    path = atomic.write_text(tmp_path / "summary.json", "{}")
    assert path.stat().st_mode & 0o777 == 0o666 & ~atomic._UMASK


def test_an_earlier_run_is_not_replaced_without_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    assert main([*RUN, "--out", str(out)]) == 0
    before = (out / "summary.json").read_bytes()
    assert main([*RUN, "--duration", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == (f"track.py: error: --out {str(out)!r} already holds a run (log.csv, log.npz, "
                   "summary.json); give a new folder, or --overwrite to replace it\n")
    assert (out / "summary.json").read_bytes() == before
    (out / "joints.png").write_bytes(b"an earlier plot")
    assert main([*RUN, "--duration", "2", "--out", str(out), "--overwrite"]) == 0
    assert json.loads((out / "summary.json").read_text())["steps"] == 201
    assert not (out / "joints.png").exists()  # the earlier run's plot does not stay beside it


def test_a_folder_of_other_files_is_a_valid_out(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    assert main([*RUN, "--out", str(tmp_path)]) == 0
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_an_existing_html_file_is_not_replaced_without_overwrite(tmp_path, capsys):
    html = tmp_path / "replay.html"
    html.write_text("mine")
    assert main([*RUN, "--out", str(tmp_path / "a"), "--html", str(html)]) == 2
    assert capsys.readouterr().err == (
        f"track.py: error: --html {str(html)!r} already exists; give a new name, or "
        "--overwrite to replace it\n")
    assert html.read_text() == "mine" and not (tmp_path / "a").exists()
    assert main([*RUN, "--out", str(tmp_path / "a"), "--html", str(html), "--overwrite"]) == 0
    assert html.read_text().startswith("<!DOCTYPE html>")


@pytest.mark.parametrize("html, words", [
    ("{tmp}", "is a folder; give a file name"),
    ("{tmp}/", "is a folder; give a file name"),
    ("{tmp}/missing/r.html", "folder '{tmp}/missing' does not exist"),
])
def test_an_html_path_that_cannot_be_a_file_is_refused_first(tmp_path, capsys, html, words):
    html, words = html.format(tmp=tmp_path), words.format(tmp=tmp_path)
    assert main([*RUN, "--out", str(tmp_path / "a"), "--html", html]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not (tmp_path / "a").exists()


def test_an_unwritable_folder_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    real = atomic.tempfile.mkstemp

    def read_only(*args, dir=None, **kwargs):
        if Path(dir) == tmp_path / "ro":
            raise OSError(30, "Read-only file system")
        return real(*args, dir=dir, **kwargs)

    (tmp_path / "ro").mkdir()
    monkeypatch.setattr(atomic.tempfile, "mkstemp", read_only)
    assert main([*RUN, "--out", str(tmp_path / "ro" / "run")]) == 2
    assert capsys.readouterr().err == (
        f"track.py: error: --out: cannot write in {str(tmp_path / 'ro')!r}: Read-only file "
        "system\n")
    assert main([*RUN, "--out", str(tmp_path / "a"), "--html",
                 str(tmp_path / "ro" / "r.html")]) == 2
    assert "--html: cannot write in" in capsys.readouterr().err
    assert list((tmp_path / "ro").iterdir()) == []


def test_a_full_disk_while_writing_the_html_leaves_no_file(tmp_path, capsys, monkeypatch):
    import stack.viz.html_page as html_page

    def full(path, text):
        with atomic.atomic_path(path) as tmp:
            tmp.write_text(text[:100])
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(html_page, "write_text", full)
    html = tmp_path / "r.html"
    assert main([*RUN, "--out", str(tmp_path / "a"), "--html", str(html)]) == 2
    assert capsys.readouterr().err == (
        f"track.py: error: cannot write --html {str(html)!r}: No space left on device\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a"]  # no 0-byte or partial page


def test_a_full_disk_while_saving_the_log_is_one_line(tmp_path, capsys, monkeypatch):
    def full(self, path):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(RunLog, "save_npz", full)
    out = tmp_path / "run"
    assert main([*RUN, "--out", str(out)]) == 2
    assert capsys.readouterr().err == (
        f"track.py: error: cannot write the outputs to {out}: No space left on device\n")
    assert not (out / "summary.json").exists()  # no summary: the folder holds no whole run


def test_a_closed_stdout_is_not_a_traceback():
    """track.py | head: the reader has gone before the summary is printed."""
    read, write = os.pipe()
    os.close(read)  # every write to the pipe now fails with EPIPE
    try:
        proc = subprocess.run([sys.executable, str(TRACK), "--list-robots"], stdout=write,
                              stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(write)
    assert proc.returncode == 0 and proc.stderr == ""
