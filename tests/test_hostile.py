"""Hostile inputs and faults: every defect found by trying the stack as a hostile user would
(issue 14) is reproduced here, run through track.py's main as a user runs it: one line on
stderr, no traceback, exit 2 for a mistake or an environment fault, 1 only for divergence."""

import re
from pathlib import Path

import numpy as np
import pytest

from stack.catalogue import shipped_urdf_dir
from stack.cli.track import main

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
