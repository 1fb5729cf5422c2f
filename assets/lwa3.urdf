<?xml version="1.0"?>
<!--
  Schunk LWA3, "standard" variant, with a spherical pusher on the flange.

  Kinematics and limits: ../shared/docs/lwa3-hardware.md (from schunk_description's standard LWA3):
  seven revolute joints about their local z, frames alternating by -pi/2 / +pi/2 about x
  (roll-pitch-roll-pitch-roll-pitch-roll, every DH a = 0); base -> joint 1 0.300 m,
  joint 2 -> joint 3 0.328 m, joint 4 -> joint 5 0.2765 m, joint 6 -> joint 7 (flange) 0.237448 m.
  At q = 0 the arm stands straight up.

  Inertias: not published. Each link is modelled as a solid aluminium-housed cylinder with the
  link mass of lwa3-hardware.md (marked unverified there): links 2, 4 and 6 as tubes spanning their
  segment (radius 60, 55, 45 mm), links 1, 3, 5 and 7 as modules 120 mm (60 mm for the flange)
  long centred on their joint (radius 65, 60, 50, 40 mm). I = m(3r^2 + h^2)/12 across the axis,
  m r^2 / 2 along it. They only shape the simulator's dynamics; the velocity-servoed joints track
  regardless.

  Visuals: the same cylinders (and the pusher's sphere and stem), so that a URDF viewer shows the
  arm; the base is drawn as a pedestal of radius 80 mm up to joint 1. Only the pusher collides.

  Pusher: a 0.12 m stem (radius 6 mm) ending in a sphere whose centre is the tool point. The sphere's
  radius here is the default (15 mm); a scenario may override it. The stem is long enough that the
  flange stays above a 5 cm box while the sphere pushes its side 20 mm above the table.
-->
<robot name="lwa3">
  <material name="housing"><color rgba="0.62 0.64 0.68 1"/></material>
  <material name="pusher"><color rgba="0.85 0.45 0.1 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.068" ixy="0" ixz="0" iyy="0.068" iyz="0" izz="0.016"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.3"/></geometry>
      <material name="housing"/>
    </visual>
  </link>

  <joint name="arm_1_joint" type="revolute">
    <parent link="base_link"/>
    <child link="arm_1_link"/>
    <origin xyz="0 0 0.300" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1415" upper="3.1415" velocity="2.0" effort="370"/>
  </joint>
  <link name="arm_1_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="5.99"/>
      <inertia ixx="0.01351" ixy="0" ixz="0" iyy="0.01351" iyz="0" izz="0.01265"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.12"/></geometry>
      <material name="housing"/>
    </visual>
  </link>

  <joint name="arm_2_joint" type="revolute">
    <parent link="arm_1_link"/>
    <child link="arm_2_link"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.97" upper="1.97" velocity="2.0" effort="370"/>
  </joint>
  <link name="arm_2_link">
    <inertial>
      <origin xyz="0 -0.164 0" rpy="0 0 0"/>
      <mass value="5.73"/>
      <inertia ixx="0.05653" ixy="0" ixz="0" iyy="0.01031" iyz="0" izz="0.05653"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.164 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.328"/></geometry>
      <material name="housing"/>
    </visual>
  </link>

  <joint name="arm_3_joint" type="revolute">
    <parent link="arm_2_link"/>
    <child link="arm_3_link"/>
    <origin xyz="0 -0.328 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1415" upper="3.1415" velocity="2.0" effort="176"/>
  </joint>
  <link name="arm_3_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.21"/>
      <inertia ixx="0.00884" ixy="0" ixz="0" iyy="0.00884" iyz="0" izz="0.00758"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="housing"/>
    </visual>
  </link>

  <joint name="arm_4_joint" type="revolute">
    <parent link="arm_3_link"/>
    <child link="arm_4_link"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.97" upper="1.97" velocity="2.0" effort="176"/>
  </joint>
  <link name="arm_4_link">
    <inertial>
      <origin xyz="0 -0.13825 0" rpy="0 0 0"/>
      <mass value="3.67"/>
      <inertia ixx="0.02616" ixy="0" ixz="0" iyy="0.00555" iyz="0" izz="0.02616"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.13825 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.055" length="0.2765"/></geometry>
      <material name="housing"/>
    </visual>
  </link>

  <joint name="arm_5_joint" type="revolute">
    <parent link="arm_4_link"/>
    <child link="arm_5_link"/>
    <origin xyz="0 -0.2765 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1415" upper="3.1415" velocity="2.0" effort="41.6"/>
  </joint>
  <link name="arm_5_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.31"/>
      <inertia ixx="0.00422" ixy="0" ixz="0" iyy="0.00422" iyz="0" izz="0.00289"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.12"/></geometry>
      <material name="housing"/>
    </visual>
  </link>

  <joint name="arm_6_joint" type="revolute">
    <parent link="arm_5_link"/>
    <child link="arm_6_link"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.97" upper="1.97" velocity="2.0" effort="20.1"/>
  </joint>
  <link name="arm_6_link">
    <inertial>
      <origin xyz="0 -0.118724 0" rpy="0 0 0"/>
      <mass value="2.06"/>
      <inertia ixx="0.01072" ixy="0" ixz="0" iyy="0.00209" iyz="0" izz="0.01072"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.118724 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.237448"/></geometry>
      <material name="housing"/>
    </visual>
  </link>

  <joint name="arm_7_joint" type="revolute">
    <parent link="arm_6_link"/>
    <child link="arm_7_link"/>
    <origin xyz="0 -0.237448 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1415" upper="3.1415" velocity="2.0" effort="9.6"/>
  </joint>
  <link name="arm_7_link">
    <inertial>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <mass value="1.12"/>
      <inertia ixx="0.00078" ixy="0" ixz="0" iyy="0.00078" iyz="0" izz="0.00090"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.06"/></geometry>
      <material name="housing"/>
    </visual>
  </link>

  <!-- The pusher: stem and sphere, rigidly on the flange. -->
  <joint name="pusher_joint" type="fixed">
    <parent link="arm_7_link"/>
    <child link="pusher_link"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
  </joint>
  <link name="pusher_link">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <mass value="0.15"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.00001"/>
    </inertial>
    <collision name="pusher_sphere">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.015"/></geometry>
    </collision>
    <collision name="pusher_stem">
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.006" length="0.09"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.015"/></geometry>
      <material name="pusher"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.006" length="0.09"/></geometry>
      <material name="pusher"/>
    </visual>
  </link>
</robot>
