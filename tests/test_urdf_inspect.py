"""The URDF inspection (a plain XML read), alone and as part of the load-time model check."""

import logging

import pytest
from conftest import planar_chain_urdf

import stack
from stack.model.urdf_inspect import inspect_urdf

INERTIAL = (
    '<inertial><mass value="1.0"/>'
    '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>'
)
LIMIT = '<limit lower="-3" upper="3" effort="50" velocity="2"/>'


def _joint(name, parent, child, kind="revolute", limit=LIMIT, extra=""):
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>{limit}{extra}</joint>'
    )


def _link(name, inertial=INERTIAL, geometry=""):
    return f'<link name="{name}">{inertial}{geometry}</link>'


def _robot(*parts):
    return f'<?xml version="1.0"?><robot name="t"><link name="base"/>{"".join(parts)}</robot>'


def _by_level(findings, level):
    return [f.message for f in findings if f.level == level]


GOOD = _robot(
    _joint("j1", "base", "l1"),
    _link("l1"),
    _joint("j2", "l1", "l2"),
    _link("l2"),
    _joint("tool_joint", "l2", "tool", kind="fixed", limit=""),
    _link("tool", inertial=""),
)


def test_a_clean_urdf_gets_counts_only():
    findings = inspect_urdf(GOOD)
    assert [f.level for f in findings] == ["info", "info", "info"]
    assert findings[0].message == "3 joints (2 revolute, 1 fixed); 2 of them move"
    assert "'tool'" in findings[1].message and "fine" in findings[1].message
    assert findings[2].message == "the URDF names no mesh files (any geometry is primitives)"


def test_mimic_joint():
    text = _robot(
        _joint("j1", "base", "l1"),
        _link("l1"),
        _joint("j2", "l1", "l2", extra='<mimic joint="j1" multiplier="-1" offset="0.5"/>'),
        _link("l2"),
        _joint("j3", "l2", "l3", extra='<mimic joint="nope"/>'),
        _link("l3"),
    )
    findings = inspect_urdf(text)
    warnings = _by_level(findings, "warning")
    assert len(warnings) == 1
    assert "joint 'j2' mimics joint 'j1'" in warnings[0] and "q = -1·q_j1 + 0.5" in warnings[0]
    assert _by_level(findings, "error") == [
        "joint 'j3' mimics joint 'nope', which the URDF does not define"
    ]


def test_missing_inertial():
    text = _robot(
        _joint("j1", "base", "l1"),
        _link("l1"),
        _joint("j2", "l1", "l2"),
        _link("l2", inertial=""),
        _joint("j3", "l2", "l3"),
        _link("l3", inertial='<inertial><mass value="0"/></inertial>'),
    )
    warnings = _by_level(inspect_urdf(text), "warning")
    assert len(warnings) == 2
    assert warnings[0].startswith("link 'l2', moved by joint 'j2', has no <inertial>")
    assert warnings[1].startswith("link 'l3', moved by joint 'j3', has zero mass")


def test_massless_link_fixed_to_a_massive_one_is_not_a_warning():
    text = _robot(
        _joint("j1", "base", "l1"),
        _link("l1", inertial=""),
        _joint("f", "l1", "body", kind="fixed", limit=""),
        _link("body"),
    )
    findings = inspect_urdf(text)
    assert _by_level(findings, "warning") == []
    assert any("'l1'" in m for m in _by_level(findings, "info"))


def test_missing_effort_limits():
    text = _robot(
        _joint("j1", "base", "l1", limit='<limit lower="-1" upper="1" velocity="2"/>'),
        _link("l1"),
        _joint("j2", "l1", "l2", kind="continuous", limit=""),
        _link("l2"),
        _joint("j3", "l2", "l3", limit=LIMIT.replace('effort="50"', 'effort="0"')),
        _link("l3"),
        _joint("j4", "l3", "l4"),
        _link("l4"),
    )
    assert _by_level(inspect_urdf(text), "warning") == [
        "joint 'j1' has no effort limit: torques will not saturate",
        "joint 'j2' has no <limit> element, so no effort limit: torques will not saturate",
        "joint 'j3' has no effort limit: torques will not saturate",
    ]


def test_mesh_count_and_unresolved_uris(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "a.stl").write_text("solid a\nendsolid a\n")
    mesh = '<visual><geometry><mesh filename="{}"/></geometry></visual>'
    text = _robot(
        _joint("j1", "base", "l1"),
        _link("l1", geometry=mesh.format("meshes/a.stl")),
        _joint("j2", "l1", "l2"),
        _link("l2", geometry=mesh.format("package://pkg/meshes/b.stl")),
    )
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    errors = _by_level(inspect_urdf(path), "error")
    assert len(errors) == 1
    assert errors[0].startswith("only 1 of 2 mesh files resolve (1 of 2 visual)")
    assert "'package://pkg/meshes/b.stl'" in errors[0] and "meshes/a.stl" not in errors[0]
    pkg = tmp_path / "share" / "pkg" / "meshes"
    pkg.mkdir(parents=True)
    (pkg / "b.stl").write_text("solid b\nendsolid b\n")
    findings = inspect_urdf(path, [tmp_path / "share"])
    assert _by_level(findings, "error") == []
    assert "all 2 mesh files resolve (2 of 2 visual)" in _by_level(findings, "info")
    # relative paths start from the working directory for XML text, not the file's folder
    assert "none of 2 mesh files resolve" in _by_level(inspect_urdf(text), "error")[0]


def test_silent_and_tolerant(capfd, caplog):
    with caplog.at_level(logging.DEBUG):
        inspect_urdf(GOOD)
        findings = inspect_urdf('<robot name="x"><joint name="j" type="revolute"/></robot>')
    assert capfd.readouterr() == ("", "")
    assert caplog.records == []
    assert [f.level for f in findings] == ["warning"]
    assert findings[0].message == ("cannot read the URDF's structure (joint 'j' has no "
                                   "<parent link> or <child link>); not inspected")


def test_missing_file_is_a_load_error(tmp_path):
    with pytest.raises(stack.RobotLoadError, match="does not exist"):
        inspect_urdf(tmp_path / "nope.urdf")


# ------------------------------------------------------------------------ in check_model
def _load(tmp_path, text, **kwargs):
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    return stack.load_robot(path, gravity=False, **kwargs)


def test_check_model_reports_warnings_not_counts(tmp_path):
    assert _load(tmp_path, GOOD).findings == []


def test_mimic_in_the_model_unless_locked(tmp_path):
    text = _robot(
        _joint("j1", "base", "l1"),
        _link("l1"),
        _joint("j2", "l1", "l2", extra='<mimic joint="j1"/>'),
        _link("l2"),
    )
    robot = _load(tmp_path, text)
    assert robot.nv == 2 and len(robot.findings) == 1 and "'j2' mimics" in robot.findings[0].message
    assert _load(tmp_path, text, locked_joints=["j2"]).findings == []


def test_effort_limit_reported_once(tmp_path):
    text = _robot(
        _joint("j1", "base", "l1", kind="continuous", limit=""),
        _link("l1"),
    )
    assert [f.message for f in _load(tmp_path, text).findings] == [
        "joint 'j1' has no <limit> element, so no effort limit: torques will not saturate"
    ]


def test_massless_tip_reported_once(tmp_path):
    robot = stack.load_robot(_write(tmp_path, planar_chain_urdf([0.5, 0.4], [1.0, 0.0])))
    about_tip = [f.message for f in robot.findings if "joint2" in f.message]
    assert len(about_tip) == 1 and "moves no mass" in about_tip[0]
    text = _robot(
        _joint("j1", "base", "l1"),
        _link("l1"),
        _joint("j2", "l1", "l2"),
        _link("l2", inertial=""),
        _joint("j3", "l2", "l3"),
        _link("l3"),
    )
    messages = [f.message for f in _load(tmp_path, text).findings]
    assert len(messages) == 1 and messages[0].startswith("link 'l2', moved by joint 'j2'")


def _write(tmp_path, text, name="chain.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path
