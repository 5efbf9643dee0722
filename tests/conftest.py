import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import stack  # noqa: E402
from stack.task_space import TaskSpace  # noqa: E402


@pytest.fixture(scope="session")
def two_link():
    return stack.load_robot("two_link")


@pytest.fixture(scope="session")
def two_link_no_g():
    return stack.load_robot("two_link", gravity=False)


@pytest.fixture(scope="session")
def two_link_task(two_link):
    return TaskSpace(two_link)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)




def planar_chain_urdf(lengths, masses, name="chain") -> str:
    """A planar chain like the shipped arm (joints about world −y), for redundancy tests."""
    parts, parent = [], "base"
    for i, (a, m) in enumerate(zip(lengths, masses), start=1):
        origin = '0 0 0" rpy="1.5707963267948966 0 0' if i == 1 else f'{lengths[i - 2]} 0 0'
        parts.append(
            f'<joint name="joint{i}" type="revolute"><parent link="{parent}"/>'
            f'<child link="link{i}"/><origin xyz="{origin}"/><axis xyz="0 0 1"/>'
            '<limit lower="-6.3" upper="6.3" effort="200" velocity="10"/></joint>'
            f'<link name="link{i}"><inertial><origin xyz="{a / 2} 0 0"/><mass value="{m}"/>'
            # (a rod along x: I_xx ≤ I_yy + I_zz, as every rigid body's principal moments)
            f'<inertia ixx="{min(0.001, m * a * a / 12)}" ixy="0" ixz="0" '
            f'iyy="{m * a * a / 12}" iyz="0" izz="{m * a * a / 12}"/></inertial></link>'
        )
        parent = f"link{i}"
    parts.append(
        f'<joint name="tip_joint" type="fixed"><parent link="{parent}"/><child link="tip"/>'
        f'<origin xyz="{lengths[-1]} 0 0"/></joint><link name="tip"/>'
    )
    return f'<?xml version="1.0"?><robot name="{name}"><link name="base"/>{"".join(parts)}</robot>'


@pytest.fixture(scope="session")
def three_link(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "three_link.urdf"
    path.write_text(planar_chain_urdf([0.5, 0.4, 0.3], [2.0, 1.5, 1.0], "three_link"))
    return stack.load_robot(path, home=[0.3, 0.8, 0.6])


def default_sigint() -> None:
    """``preexec_fn`` of every child a test sends SIGINT: the child starts with SIGINT at its
    default (Python's KeyboardInterrupt), however this process was launched. A background
    job of a non-interactive shell, ``nohup`` and some CI runners start the test command
    with SIGINT ignored, and a child inherits that; the program rightly keeps an inherited
    "ignore SIGINT", so the signal the test sends would do nothing
    (tests/test_interrupts.py runs one of them so)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def signal_when_ready(cmd: list[str], ready, signum: int, wait: float = 60.0):
    """Start ``cmd`` (SIGINT at its default: :func:`default_sigint`), send it ``signum`` once
    ``ready()`` holds (or it has exited, or after ``wait`` seconds), and return (exit status,
    stdout, stderr, whether it was ready); the process is killed and reaped whatever
    happens."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + wait
        while proc.poll() is None and time.monotonic() < deadline and not ready():
            time.sleep(0.01)
        was_ready = ready()
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, stdout, stderr, was_ready
