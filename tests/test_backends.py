"""Choosing a backend: what every install can do, with the kernels built or not.

On an install without the compiled kernels, only the Python backend exists; the comparisons
of kernel and body (tests/test_kernels.py) then have nothing to compare. Where a C++ compiler
works, the kernels must have been built: the first test fails otherwise.
"""

import os
import shutil
import subprocess

import numpy as np
import pytest

from stack.controllers import Reference, kernels, make_controller
from stack.controllers.joint import PIDGravity
from stack.errors import InvalidArgument
from stack.presets import preset
from stack.scenario import run
from stack.task_space import TaskSpace

HERE = ["python"] + (["compiled"] if kernels.EXTENSION is not None else [])


def _compiler_works(tmp_path) -> bool:
    cxx = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++")
    if not cxx:
        return False
    source = tmp_path / "probe.cpp"
    source.write_text("int main() { return 0; }\n")
    try:
        return subprocess.run([cxx, str(source), "-o", str(tmp_path / "probe")],
                              capture_output=True, timeout=60).returncode == 0
    except OSError:
        return False


def test_the_kernels_are_built_where_a_compiler_works(tmp_path):
    if os.environ.get("STACK_PURE_PYTHON"):
        assert kernels.EXTENSION is None and kernels.UNAVAILABLE == "STACK_PURE_PYTHON is set"
    elif _compiler_works(tmp_path):
        assert kernels.EXTENSION is not None, kernels.UNAVAILABLE
    else:
        assert kernels.EXTENSION is None and "not built" in kernels.UNAVAILABLE


@pytest.mark.parametrize("backend", HERE)
def test_gains_set_later_are_shaped_and_reach_the_kernel(two_link, backend):
    c = make_controller("pd-gravity", two_link, backend=backend)
    c.reset(1e-3)
    c.set_gains(kp=10.0, kd=[2.0, 3.0])  # a scalar and a vector, as at construction
    np.testing.assert_array_equal(c.kp, 10.0 * np.eye(2))
    q, v = two_link.home, np.array([0.5, -1.0])
    ref = Reference(two_link.home + 0.1, np.zeros(2), np.zeros(2))
    tau = c.step(0.0, q, v, ref)
    expected = 10.0 * 0.1 + np.array([2.0, 3.0]) * (0.0 - v) + two_link.gravity(q)
    np.testing.assert_allclose(tau, expected, rtol=1e-13)
    with pytest.raises(InvalidArgument, match=r"gain kd has 3 values, expected 1 or 2"):
        c.set_gains(kd=[1.0, 2.0, 3.0])
    with pytest.raises(InvalidArgument, match="gain kp must be positive"):
        c.set_gains(kp=-1.0)
    with pytest.raises(InvalidArgument, match="PDGravity takes kp, kd; ki given"):
        c.set_gains(ki=1.0)
    np.testing.assert_allclose(c.step(0.0, q, v, ref), expected, rtol=1e-13)  # unchanged
    c.set_gains(kp=-1.0, any_sign=True)  # the stability analysis probes unstable gains so
    np.testing.assert_allclose(
        c.step(0.0, q, np.zeros(2), ref), -0.1 + two_link.gravity(q), rtol=1e-13
    )


@pytest.mark.parametrize("backend", HERE)
def test_gains_and_the_period_cannot_be_assigned_past_the_kernel(two_link, backend):
    c = make_controller("pid-gravity", two_link, backend=backend)
    c.reset(0.01)
    with pytest.raises(InvalidArgument, match=r"PIDGravity.kp is set with set_gains\(kp=...\)"):
        c.kp = 9.0 * np.eye(2)
    with pytest.raises(InvalidArgument, match=r"the control period is set by reset\(dt\)"):
        c.dt = 0.5
    # all or nothing: a bad kd leaves kp (and the kernel's kp) as they were
    with pytest.raises(InvalidArgument, match="gain kd must be positive"):
        c.set_gains(kp=10.0, kd=-1.0)
    np.testing.assert_array_equal(c.kp, 4.0 * np.eye(2))
    assert c.dt == 0.01
    q, ref = two_link.home, Reference(two_link.home + 0.1, np.zeros(2), np.zeros(2))
    tau = c.step(0.0, q, np.zeros(2), ref)
    expected = 4 * 0.1 + 4 * (0.1 * 0.01) + two_link.gravity(q)  # kp e + ki ∫e + g, dt 0.01
    np.testing.assert_allclose(tau, expected, rtol=1e-13)


def test_backend_compiled_says_why_it_cannot(two_link):
    with pytest.raises(InvalidArgument, match="anti-windup 'clamp' runs only in the Python body"):
        make_controller("pid-gravity", two_link, anti_windup="clamp", backend="compiled")
    with pytest.raises(InvalidArgument, match="'feed-forward' is a law without a compiled kernel"):
        make_controller("feed-forward", two_link, backend="compiled")
    with pytest.raises(InvalidArgument, match="unknown backend 'fast'; valid backends: auto, "
                                              "compiled, python"):
        make_controller("computed-torque", two_link, backend="fast")
    # auto: anti-windup runs the Python body, which has it
    assert make_controller("pid-gravity", two_link, anti_windup="clamp").backend == "python"


def test_without_the_extension_auto_runs_python_and_compiled_says_why(two_link, monkeypatch):
    monkeypatch.setattr(kernels, "EXTENSION", None)
    monkeypatch.setattr(kernels, "UNAVAILABLE", "the compiled kernels are not built (test)")
    c = make_controller("computed-torque", two_link)
    assert c.backend == "python" and c.kernel is None
    with pytest.raises(InvalidArgument, match="not built"):
        make_controller("computed-torque", two_link, backend="compiled")
    log, setup = run(preset("report-e6").replace(duration=0.5))
    assert setup.settings["backend"] == "python"
    assert "not built" in setup.settings["backend_note"]


def test_subclasses_and_other_task_spaces_run_their_python_body(two_link, two_link_task):
    class Mine(PIDGravity):
        def compute(self, t, q, v, ref):
            return np.full(2, 123.0)

    c = Mine(two_link)  # built directly: a plain Python controller
    assert c.backend == "python" and c.kernel is None
    assert c.step(0.0, two_link.home, np.zeros(2), Reference(two_link.home)) == pytest.approx(
        [123.0, 123.0]
    )
    with pytest.raises(InvalidArgument, match="Mine subclasses 'pid-gravity'"):
        kernels.build(c, PIDGravity)

    class MyTask(TaskSpace):
        pass

    assert make_controller("task-pd-gravity", two_link, MyTask(two_link)).backend == "python"
    with pytest.raises(InvalidArgument, match="the task is a MyTask, not a TaskSpace"):
        make_controller("task-pd-gravity", two_link, MyTask(two_link), backend="compiled")


def test_a_python_controller_copies_and_pickles(two_link):
    import copy
    import pickle

    c = make_controller("computed-torque", two_link, kp=9.0, kd=6.0, backend="python")
    c.reset(1e-3)
    q, v = np.array([0.2, 0.4]), np.array([0.1, -0.3])
    ref = Reference(np.array([0.3, 0.1]), np.zeros(2), np.array([1.0, 2.0]))
    tau = c.step(0.0, q, v, ref)
    for other in (copy.copy(c), copy.deepcopy(c), pickle.loads(pickle.dumps(c))):
        np.testing.assert_allclose(other.step(0.0, q, v, ref), tau, rtol=1e-14)
