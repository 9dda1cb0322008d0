<?xml version="1.0"?>
<!-- Test fixture: a 5-joint chain with two prismatic joints (one on an unaligned axis, one along -z)
     between revolute ones, for the compiled dynamics against Pinocchio (tests/test_compiled.py). -->
<robot name="slider-arm">
  <link name="base_link"/>
  <joint name="j1" type="revolute">
    <parent link="base_link"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="80" velocity="2"/>
    <dynamics damping="0.2"/>
  </joint>
  <link name="l1">
    <inertial><origin xyz="0.02 0 0.1" rpy="0.1 0 0"/><mass value="3.0"/>
      <inertia ixx="0.03" ixy="0.001" ixz="0" iyy="0.025" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="lift" type="prismatic">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0 0.05 0.2" rpy="0 0.3 0"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-0.2" upper="0.4" effort="300" velocity="0.5"/>
    <dynamics damping="5"/>
  </joint>
  <link name="l2">
    <inertial><origin xyz="0 0 0.1" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0.002" iyy="0.02" iyz="0" izz="0.005"/></inertial>
  </link>
  <joint name="j3" type="revolute">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="40" velocity="2"/>
  </joint>
  <link name="l3">
    <inertial><origin xyz="0.15 0 0" rpy="0 0 0.2"/><mass value="1.5"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/></inertial>
  </link>
  <joint name="reach" type="prismatic">
    <parent link="l3"/><child link="l4"/>
    <origin xyz="0.3 0 0" rpy="0 1.5707963267948966 0"/><axis xyz="0 0 -1"/>
    <limit lower="-0.1" upper="0.1" effort="100" velocity="0.3"/>
  </joint>
  <link name="l4">
    <inertial><origin xyz="0 0 0.05" rpy="0 0 0"/><mass value="0.8"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.0005"/></inertial>
  </link>
  <joint name="j5" type="revolute">
    <parent link="l4"/><child link="l5"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="3"/>
  </joint>
  <link name="l5">
    <inertial><origin xyz="0 0.03 0.02" rpy="0 0 0"/><mass value="0.4"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0002"/></inertial>
  </link>
  <link name="tool0"/>
  <joint name="tool0_joint" type="fixed">
    <parent link="l5"/><child link="tool0"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
  </joint>
</robot>
