<?xml version="1.0"?>
<!-- KUKA LBR iiwa 14 R820 for scp-wbc. Kinematics, limits and inertial figures are the
     published ones (see robots/iiwa14/README.md); geometry is simple cylinders. -->
<robot name="iiwa14">
  <material name="orange"><color rgba="1.0 0.4235 0.0392 1"/></material>
  <material name="grey"><color rgba="0.4 0.4 0.4 1"/></material>
  <link name="base"/>
  <joint name="base_fixed" type="fixed"><parent link="base"/><child link="link_0"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="link_0">
    <inertial><origin xyz="-0.1 0 0.07" rpy="0 0 0"/><mass value="5.0"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.03"/></inertial>
    <visual><origin xyz="0 0 0.07875" rpy="0 0 0"/><geometry><cylinder radius="0.075" length="0.1575"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0.07875" rpy="0 0 0"/><geometry><cylinder radius="0.075" length="0.1575"/></geometry></collision>
  </link>
  <link name="link_1">
    <inertial><origin xyz="0 -0.03 0.12" rpy="0 0 0"/><mass value="5.76"/><inertia ixx="0.033" ixy="0" ixz="0" iyy="0.0333" iyz="0" izz="0.0123"/></inertial>
    <visual><origin xyz="0 0 0.10125" rpy="0 0 0"/><geometry><cylinder radius="0.07" length="0.2025"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0.10125" rpy="0 0 0"/><geometry><cylinder radius="0.07" length="0.2025"/></geometry></collision>
  </link>
  <link name="link_2">
    <inertial><origin xyz="0.0003 0.059 0.042" rpy="0 0 0"/><mass value="6.35"/><inertia ixx="0.0305" ixy="0" ixz="0" iyy="0.0304" iyz="0" izz="0.011"/></inertial>
    <visual><origin xyz="0 0.10225 0" rpy="-1.570796327 0 0"/><geometry><cylinder radius="0.07" length="0.2045"/></geometry><material name="orange"/></visual>
    <collision><origin xyz="0 0.10225 0" rpy="-1.570796327 0 0"/><geometry><cylinder radius="0.07" length="0.2045"/></geometry></collision>
  </link>
  <link name="link_3">
    <inertial><origin xyz="0 0.03 0.13" rpy="0 0 0"/><mass value="3.5"/><inertia ixx="0.025" ixy="0" ixz="0" iyy="0.0238" iyz="0" izz="0.0076"/></inertial>
    <visual><origin xyz="0 0 0.10775" rpy="0 0 0"/><geometry><cylinder radius="0.065" length="0.2155"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0.10775" rpy="0 0 0"/><geometry><cylinder radius="0.065" length="0.2155"/></geometry></collision>
  </link>
  <link name="link_4">
    <inertial><origin xyz="0 0.067 0.034" rpy="0 0 0"/><mass value="3.5"/><inertia ixx="0.017" ixy="0" ixz="0" iyy="0.0164" iyz="0" izz="0.006"/></inertial>
    <visual><origin xyz="0 0.09225 0" rpy="-1.570796327 0 0"/><geometry><cylinder radius="0.065" length="0.1845"/></geometry><material name="orange"/></visual>
    <collision><origin xyz="0 0.09225 0" rpy="-1.570796327 0 0"/><geometry><cylinder radius="0.065" length="0.1845"/></geometry></collision>
  </link>
  <link name="link_5">
    <inertial><origin xyz="0.0001 0.021 0.076" rpy="0 0 0"/><mass value="3.5"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.0087" iyz="0" izz="0.00449"/></inertial>
    <visual><origin xyz="0 0 0.10775" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.2155"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0.10775" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.2155"/></geometry></collision>
  </link>
  <link name="link_6">
    <inertial><origin xyz="0 0.0006 0.0004" rpy="0 0 0"/><mass value="1.8"/><inertia ixx="0.0049" ixy="0" ixz="0" iyy="0.0047" iyz="0" izz="0.0036"/></inertial>
    <visual><origin xyz="0 0.0405 0" rpy="-1.570796327 0 0"/><geometry><cylinder radius="0.055" length="0.081"/></geometry><material name="orange"/></visual>
    <collision><origin xyz="0 0.0405 0" rpy="-1.570796327 0 0"/><geometry><cylinder radius="0.055" length="0.081"/></geometry></collision>
  </link>
  <link name="link_7">
    <inertial><origin xyz="0 0 0.02" rpy="0 0 0"/><mass value="1.2"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
    <visual><origin xyz="0 0 0.0225" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.045"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0.0225" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.045"/></geometry></collision>
  </link>
  <joint name="joint_1" type="revolute"><parent link="link_0"/><child link="link_1"/><origin xyz="0 0 0.1575" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.96705972839" upper="2.96705972839" velocity="1.4835298641951802" effort="320"/><dynamics damping="0.5" friction="0.0"/></joint>
  <joint name="joint_2" type="revolute"><parent link="link_1"/><child link="link_2"/><origin xyz="0 0 0.2025" rpy="1.570796327 0 3.141592654"/><axis xyz="0 0 1"/><limit lower="-2.09439510239" upper="2.09439510239" velocity="1.4835298641951802" effort="320"/><dynamics damping="0.5" friction="0.0"/></joint>
  <joint name="joint_3" type="revolute"><parent link="link_2"/><child link="link_3"/><origin xyz="0 0.2045 0" rpy="1.570796327 0 3.141592654"/><axis xyz="0 0 1"/><limit lower="-2.96705972839" upper="2.96705972839" velocity="1.7453292519943295" effort="176"/><dynamics damping="0.5" friction="0.0"/></joint>
  <joint name="joint_4" type="revolute"><parent link="link_3"/><child link="link_4"/><origin xyz="0 0 0.2155" rpy="1.570796327 0 0"/><axis xyz="0 0 1"/><limit lower="-2.09439510239" upper="2.09439510239" velocity="1.3089969389957472" effort="176"/><dynamics damping="0.5" friction="0.0"/></joint>
  <joint name="joint_5" type="revolute"><parent link="link_4"/><child link="link_5"/><origin xyz="0 0.1845 0" rpy="-1.570796327 3.141592654 0"/><axis xyz="0 0 1"/><limit lower="-2.96705972839" upper="2.96705972839" velocity="2.2689280275926285" effort="110"/><dynamics damping="0.5" friction="0.0"/></joint>
  <joint name="joint_6" type="revolute"><parent link="link_5"/><child link="link_6"/><origin xyz="0 0 0.2155" rpy="1.570796327 0 0"/><axis xyz="0 0 1"/><limit lower="-2.09439510239" upper="2.09439510239" velocity="2.356194490192345" effort="40"/><dynamics damping="0.5" friction="0.0"/></joint>
  <joint name="joint_7" type="revolute"><parent link="link_6"/><child link="link_7"/><origin xyz="0 0.081 0" rpy="-1.570796327 3.141592654 0"/><axis xyz="0 0 1"/><limit lower="-3.05432619099" upper="3.05432619099" velocity="2.356194490192345" effort="40"/><dynamics damping="0.5" friction="0.0"/></joint>
  <link name="flange"/>
  <joint name="flange_fixed" type="fixed"><parent link="link_7"/><child link="flange"/><origin xyz="0 0 0.045" rpy="0 0 0"/></joint>
</robot>
