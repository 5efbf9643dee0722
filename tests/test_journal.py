"""A run's journal (stack.output.journal): a process that dies by a library's abort() keeps
every step it took, and recover.py turns them into the log; a run that ends removes it."""

import resource
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# the mpc law's solve replaced by one that aborts the process (as mim-solvers' CSQP can: an
# exception inside an OpenMP region) at t = 0.05 s, the 6th step of mpc-e6 (dt = 10 ms)
ABORTING = r"""
import os, sys
from stack.controllers.mpc.law import MPC
solve = MPC._solve
def aborting(self, t, x, ref):
    if t >= 0.05 - 1e-9:
        os.abort()
    return solve(self, t, x, ref)
MPC._solve = aborting
from stack.cli.track import main
sys.exit(main(sys.argv[1:]))
"""
ARGS = ["--preset", "mpc-e6", "--duration", "0.2", "--no-plot", "--quiet"]


def _no_core():
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


def _run(args, code=None):
    command = [sys.executable, "-c", code] if code else [sys.executable,
                                                         str(ROOT / "scripts" / "track.py")]
    return subprocess.run(command + args, capture_output=True, text=True, cwd=ROOT,
                          timeout=300, preexec_fn=_no_core)


def test_an_aborted_run_keeps_its_steps_and_recover_writes_them(tmp_path):
    aborted, whole = tmp_path / "aborted", tmp_path / "whole"
    child = _run(ARGS + ["--out", str(aborted)], ABORTING)
    assert child.returncode == -signal.SIGABRT, (child.returncode, child.stderr[-500:])
    assert not (aborted / "log.npz").exists() and (aborted / "journal" / "q.npy").is_file()
    again = _run(ARGS + ["--out", str(aborted)])  # the folder holds a run: refused, as a log
    assert again.returncode == 2 and "journal" in again.stderr
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "recover.py"), str(aborted)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    assert not (aborted / "journal").exists()
    recovered = np.load(aborted / "log.npz")
    normal = _run(ARGS + ["--out", str(whole)])
    assert normal.returncode == 0, normal.stderr
    assert not (whole / "journal").exists()  # a run that ends removes its journal
    log = np.load(whole / "log.npz")
    assert len(recovered["t"]) == 5  # steps 0…4; the 6th aborted in its solve
    for name in ("t", "q", "v", "tau_cmd"):
        assert np.array_equal(recovered[name], log[name][:5]), name
    again = subprocess.run([sys.executable, str(ROOT / "scripts" / "recover.py"), str(aborted)],
                           capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert again.returncode == 2 and "no journal" in again.stderr
    assert again.stderr.count("\n") == 1
