"""The load-time model check, in plain words."""

import pytest
from conftest import planar_chain_urdf

import stack
from stack.errors import MeshNotFound


def _write(tmp_path, text, name="arm.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_massless_link_makes_M_singular(tmp_path):
    robot = stack.load_robot(_write(tmp_path, planar_chain_urdf([0.5, 0.4], [1.0, 0.0])))
    assert any("joint2" in f.message and "singular" in f.message for f in robot.findings)


def test_missing_effort_limit(tmp_path):
    text = planar_chain_urdf([0.5, 0.4], [1.0, 1.0]).replace('effort="200"', 'effort="0"', 1)
    robot = stack.load_robot(_write(tmp_path, text))
    assert [f.message for f in robot.findings] == [
        "joint 'joint1' has no effort limit: torques will not saturate"
    ]


def test_axes_parallel_to_gravity(tmp_path):
    text = planar_chain_urdf([0.5, 0.4], [1.0, 1.0]).replace(
        'rpy="1.5707963267948966 0 0"', 'rpy="0 0 0"'
    )
    robot = stack.load_robot(_write(tmp_path, text))
    assert any("parallel to gravity" in f.message for f in robot.findings)
    assert not any(robot.gravity([0.3, 0.2]))  # the reason: g(q) really is zero
    assert stack.load_robot(_write(tmp_path, text), gravity=False).findings == []


MESH_URDF = """<?xml version="1.0"?>
<robot name="meshy"><link name="base"><visual><geometry>
<mesh filename="package://my_pkg/meshes/base.stl"/></geometry></visual></link>
<joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
<link name="arm"><inertial><mass value="1"/>
<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link></robot>"""


def test_unresolved_mesh_names_the_uri(tmp_path):
    path = _write(tmp_path, MESH_URDF)
    with pytest.raises(MeshNotFound, match="package://my_pkg/meshes/base.stl"):
        stack.load_robot(path, package_dirs=[tmp_path])
    robot = stack.load_robot(path, require_meshes=False)
    assert any("package://my_pkg/meshes/base.stl" in f.message for f in robot.findings)
