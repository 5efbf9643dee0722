<?xml version="1.0"?>
<!-- The report's kinematics arm: a1 = a2 = 1 m; small point masses (0.1 kg) so it also loads as a dynamic model.
     Generated from the parameters in urdf/README.md. World: z up, gravity -z.
     The report's X-Y plane is the world x-z plane: report X = world x, report Y = world z.
     Joint frames are rolled +90 deg about x, so each joint axis (local z) is world -y and a
     positive angle raises the arm from the horizontal (theta = 0 along +x). -->
<robot name="two_link_unit">
  <material name="base_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="link1_blue"><color rgba="0.15 0.45 0.85 1"/></material>
  <material name="link2_orange"><color rgba="0.95 0.55 0.1 1"/></material>
  <material name="joint_black"><color rgba="0.1 0.1 0.1 1"/></material>
  <material name="tip_red"><color rgba="0.85 0.1 0.1 1"/></material>

  <link name="base">
    <visual>
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><box size="0.22499999999999998 0.22499999999999998 0.05"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="20.0" velocity="10.0"/>
  </joint>

  <link name="link1">
    <!-- point mass at the distal end, no rotational inertia (the report's model) -->
    <inertial>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="1.0"/></geometry>
      <material name="link1_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.052500000000000005" length="0.09"/></geometry>
      <material name="joint_black"/>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="20.0" velocity="10.0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="1.0"/></geometry>
      <material name="link2_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.052500000000000005" length="0.09"/></geometry>
      <material name="joint_black"/>
    </visual>
  </link>

  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="tip">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
      <material name="tip_red"/>
    </visual>
  </link>
</robot>
