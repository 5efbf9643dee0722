"""Hostile inputs and faults: every defect found by trying the stack as a hostile user would
(issue 14) is reproduced here, run through track.py's main as a user runs it: one line on
stderr, no traceback, exit 2 for a mistake or an environment fault, 1 only for divergence."""

import re
from pathlib import Path

import numpy as np
import pytest

from stack.cli.track import main
from stack.controllers import kernels
from stack.model.catalogue import shipped_urdf_dir

SHIPPED = (shipped_urdf_dir() / "two_link.urdf").read_text()
ZERO_INERTIA = '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'
RUN = ["--no-plot", "--duration", "0.5"]


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def write(tmp_path, text: str, name: str = "arm.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------ the model, at load time
BAD_MODELS = {
    "inertia not positive": (
        SHIPPED.replace(ZERO_INERTIA, '<inertia ixx="-1" ixy="0" ixz="0" iyy="1" iyz="0" '
                        'izz="1"/>', 1),
        "inertia that is not positive semi-definite (principal moments -1, 1, 1 kg·m²)"),
    "triangle inequality": (
        SHIPPED.replace(ZERO_INERTIA, '<inertia ixx="1" ixy="0" ixz="0" iyy="0.1" iyz="0" '
                        'izz="0.1"/>', 1),
        "break the triangle inequality"),
    "nan inertia": (SHIPPED.replace('ixx="0"', 'ixx="nan"', 1),
                    "<inertia> ixx='nan' is not a finite number"),
    "inf inertia": (SHIPPED.replace('izz="0"', 'izz="inf"', 1),
                    "<inertia> izz='inf' is not a finite number"),
    "nan mass": (SHIPPED.replace('<mass value="2.0"/>', '<mass value="nan"/>'),
                 "<mass> value='nan' is not a finite number"),
    "negative mass": (SHIPPED.replace('<mass value="2.0"/>', '<mass value="-2"/>'),
                      "has mass -2 kg: a mass cannot be negative"),
    "nan origin": (SHIPPED.replace('xyz="0.5 0 0"', 'xyz="nan 0 0"', 1),
                   "<origin> xyz='nan 0 0' is not finite"),
    "floating base": (SHIPPED.replace('type="revolute"', 'type="floating"', 1),
                      "a floating base and planar joints are not supported"),
    "no joint": ('<?xml version="1.0"?><robot name="x"><link name="base"/></robot>',
                 "the URDF has no joint: there is nothing to control"),
    "every joint fixed": (SHIPPED.replace('type="revolute"', 'type="fixed"'),
                          "no joint moves (every joint is fixed)"),
    "duplicate joint": (SHIPPED.replace('name="joint2"', 'name="joint1"'),
                        "joint name(s) 'joint1' used more than once"),
}


@pytest.mark.parametrize("case", sorted(BAD_MODELS))
def test_an_invalid_model_is_refused_in_plain_words(case, tmp_path, capsys):
    text, words = BAD_MODELS[case]
    assert main(["--urdf", str(write(tmp_path, text)), *RUN, "--out", str(tmp_path / "o")]) == 2
    line = one_error_line(capsys)
    assert "is not a valid arm" in line and words in line, line
    assert not (tmp_path / "o").exists()


def test_rounding_about_a_point_mass_is_a_point_mass():
    # an identified point-mass link comes back as rounding noise (these moments, from one
    # machine's identification of the report's arm, break I₁ + I₂ ≥ I₃ by 1.6e-17): accepted,
    # as its zero is; a moment at the floor's scale that breaks it by more is still refused
    import xml.etree.ElementTree as ET

    from stack.errors import RobotLoadError
    from stack.model.urdf_validate import INERTIA_FLOOR, validate_urdf

    noise = '<inertia ixx="6.94e-17" ixy="0" ixz="0" iyy="2.22e-16" iyz="0" izz="3.33e-16"/>'
    validate_urdf(ET.fromstring(SHIPPED.replace(ZERO_INERTIA, noise, 1)), "noise")
    f = 10 * INERTIA_FLOOR
    bad = f'<inertia ixx="{f}" ixy="0" ixz="0" iyy="{0.1 * f}" iyz="0" izz="{0.1 * f}"/>'
    with pytest.raises(RobotLoadError, match="break the triangle inequality"):
        validate_urdf(ET.fromstring(SHIPPED.replace(ZERO_INERTIA, bad, 1)), "bad")


def test_a_kinematic_loop_is_named(tmp_path, capsys):
    # joint3 closes the chain: link1 is then moved by two joints
    loop = SHIPPED.replace("</robot>", '<joint name="joint3" type="revolute"><parent '
                           'link="link2"/><child link="link1"/><axis xyz="0 0 1"/><limit '
                           'lower="-3" upper="3" effort="10" velocity="1"/></joint></robot>')
    assert main(["--urdf", str(write(tmp_path, loop)), *RUN, "--out", str(tmp_path / "o")]) == 2
    line = one_error_line(capsys)
    assert "link 'link1' is moved by two joints" in line and "kinematic loop" in line


@pytest.mark.parametrize("space", ["task", "joint"])
def test_continuous_joints_run_in_task_and_joint_space(space, tmp_path, capsys):
    text = SHIPPED.replace('type="revolute"', 'type="continuous"')
    out = tmp_path / "o"
    assert main(["--urdf", str(write(tmp_path, text)), "--space", space, "--no-plot",
                 "--quiet", "--duration", "10", "--out", str(out)]) == 0
    log = np.load(out / "log.npz")
    assert log["q"].shape[1] == 4 and log["v"].shape[1] == 2  # (cos, sin) per joint
    import json

    metrics = json.loads((out / "summary.json").read_text())["metrics"]
    if space == "task":
        assert metrics["task"]["final"] < 1e-3
    else:
        assert metrics["joint"]["final"] < 1e-2


def test_a_model_too_big_for_memory_is_refused_before_it_is_allocated(tmp_path, capsys):
    # Pinocchio's work data grows as nv³: a 2000-link chain would need terabytes (it used to
    # end in a MemoryError after 7 s and 1 GB); 60 links load as usual
    from conftest import planar_chain_urdf

    import stack

    robot = stack.load_robot(write(tmp_path, planar_chain_urdf([0.01] * 60, [0.1] * 60)))
    assert robot.nv == 60 and robot.ee_frame == "tip"
    chain = write(tmp_path, planar_chain_urdf([0.01] * 2000, [0.1] * 2000), "chain.urdf")
    assert main(["--urdf", str(chain), *RUN, "--out", str(tmp_path / "o")]) == 2
    line = one_error_line(capsys)
    assert "has 2000 degrees of freedom" in line and "grows as nv³" in line
    assert "--lock JOINT" in line


def test_urdfdom_s_own_words_are_not_muted(tmp_path, capsys):
    # an element urdfdom rejects (an unknown joint type) reaches the user in its words
    text = SHIPPED.replace('type="revolute"', 'type="hinge"', 1)
    assert main(["--urdf", str(write(tmp_path, text)), *RUN, "--out", str(tmp_path / "o")]) == 2
    line = one_error_line(capsys)
    assert "Pinocchio cannot build a model" in line and "urdfdom:" in line, line
    assert re.search(r"hinge|joint type", line), line


# ------------------------------------------------------------------ size guards
def test_a_run_too_long_for_memory_is_refused_before_allocating(tmp_path, capsys):
    import tracemalloc

    tracemalloc.start()
    try:
        code = main(["--space", "task", "--duration", "1e9", "--no-plot", "--out",
                     str(tmp_path / "o")])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert code == 2
    line = one_error_line(capsys)
    assert line.startswith("track.py: error: a run of 100,000,000,001 steps needs about 76 TB "
                           "of memory (reference 52 TB, log 24 TB), more than 50% of the ")
    assert line.endswith("available: shorten --duration or enlarge --dt (the reference is "
                         "sampled at every step)")
    assert peak < 50e6 and not (tmp_path / "o").exists()


def test_the_size_guard_names_a_log_every_that_fits(tmp_path, capsys, monkeypatch):
    import stack.sim.footprint as footprint

    steps = 100_001  # --duration 1000 at dt 0.01 on the 2-DOF arm, task space (m = 2)
    reference, log = footprint.run_bytes(steps, 2, 2, 2)
    assert (reference, log) == (8 * 5 * 13 * steps, 8 * 3 * 10 * (steps + 1))
    available = 2 * (reference + 0.26 * log)  # the log must shrink about 4 times
    monkeypatch.setattr(footprint, "available_bytes", lambda: available)
    args = ["--space", "task", "--duration", "1000", "--no-plot"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 2
    line = one_error_line(capsys)
    assert "(reference 52 MB, log 24 MB)" in line
    every = int(re.search(r"--log-every (\d+) or more", line).group(1))
    assert every == 4
    assert main([*args, "--log-every", str(every - 1), "--out", str(tmp_path / "b")]) == 2
    capsys.readouterr()
    assert main([*args, "--log-every", str(every), "--quiet", "--out", str(tmp_path / "c")]) == 0


# ------------------------------------------------------------------ divergence, said once
@pytest.mark.parametrize("backend", [
    pytest.param("compiled", marks=pytest.mark.skipif(kernels.EXTENSION is None,
                                                      reason=str(kernels.UNAVAILABLE))),
    "python",
])
def test_a_huge_gain_diverges_at_the_first_step_it_leaves_the_bound(backend, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["--space", "joint", "--kp", "1e300", "--backend", backend, *RUN, "--quiet",
                 "--out", str(out)]) == 1
    assert one_error_line(capsys) == (
        "track.py: simulation diverged at t = 0 s: torque command left the bound |τ| < 1e+09 "
        f"N·m (largest 1.96e+283 N·m); partial log in {out}")


NAN_LAW = """\
import numpy as np
from stack.controllers import Controller

class Overflowing(Controller):
    gain_names = ()

    def compute(self, t, q, v, ref):
        big = np.full(self.robot.nv, 1e308)
        return big * 10.0 if t > 0.2 else np.sqrt(np.full(self.robot.nv, -1.0 * (t > 0.1)))
"""


def test_numpy_s_runtime_warnings_do_not_reach_stderr(tmp_path, capsys):
    law = write(tmp_path, NAN_LAW, "overflowing.py")
    out = tmp_path / "o"
    assert main(["--space", "joint", "--controller", f"{law}:Overflowing", *RUN, "--quiet",
                 "--out", str(out)]) == 1
    line = one_error_line(capsys)  # (numpy warns of sqrt(-1) and of the overflow: silenced)
    assert line.startswith("track.py: simulation diverged at t = 0.11 s: torque command is NaN")


@pytest.mark.parametrize("space", ["joint", "task"])
def test_a_joint_that_moves_no_mass_is_named_before_a_torque_run(space, tmp_path, capsys):
    """Was: "diverged at t = 0 s: torque command is NaN", the cause never named."""
    text = re.sub(r'<mass value="1.0"/>', '<mass value="0"/>', SHIPPED)
    assert text != SHIPPED
    urdf = write(tmp_path, text)
    assert main(["--robot", str(urdf), "--space", space, *RUN, "--out", str(tmp_path / "o")]) == 2
    assert one_error_line(capsys) == (
        "track.py: error: arm: joint(s) 'joint2' move no mass or inertia about their axis, so "
        "the mass matrix M(q) is singular at the start and forward dynamics is undefined; give "
        "the links they move an <inertial> with mass > 0, lock them (--lock joint2), or pick a "
        "kinematic law (see --list-controllers)"
    )
    # a kinematic law needs no dynamics: the same arm runs
    assert main(["--robot", str(urdf), "--space", "joint", "--controller", "kinematic-p",
                 *RUN, "--quiet", "--out", str(tmp_path / "k")]) == 0


def test_a_lever_too_large_to_compute_with_is_named(tmp_path, capsys):
    """Found by the fuzz test: xyz="1e308 …" is finite, but mass·lever² overflows."""
    text = SHIPPED.replace('xyz="0.4 0 0"', 'xyz="1e308 1e308 1e308"', 1)
    assert text != SHIPPED
    urdf = write(tmp_path, text)
    assert main(["--robot", str(urdf), "--space", "joint", *RUN]) == 2
    assert one_error_line(capsys) == (
        f"track.py: error: URDF {str(urdf)!r} is not a valid arm: joint 'joint2': the inertia "
        "of the links it moves ('link2', 'tip') overflows: its numbers are too large to "
        "compute with (check the <origin>, <mass> and <inertia> magnitudes)"
    )


def test_a_mass_too_large_to_compute_with_is_named_before_a_torque_run(tmp_path, capsys):
    """Found by the fuzz test: <mass value="1e308"/> is finite, but m·g overflows, which ended
    as "diverged at t = 0 s: torque command is NaN"."""
    text = SHIPPED.replace('<mass value="1.0"/>', '<mass value="1e308"/>', 1)
    assert text != SHIPPED
    urdf = write(tmp_path, text)
    assert main(["--robot", str(urdf), "--space", "joint", *RUN]) == 2
    assert one_error_line(capsys) == (
        "track.py: error: arm: the dynamics overflow at the start configuration (M(q) or the "
        "gravity torque g(q) is not finite at joint(s) 'joint1', 'joint2'); the numbers are too "
        "large to compute with: check the <mass> and <inertia> magnitudes (the heaviest body, "
        "moved by joint 'joint2', has 1e+308 kg)"
    )
