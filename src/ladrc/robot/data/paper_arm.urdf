<?xml version="1.0"?>
<!-- The paper arm: a reconstruction of the 6R arm of Qiao et al. (Table 1).
     Generated from docs/paper-arm.md (every assumption is written down there).
     Link i is a uniform solid cylinder of length L_i along its frame z axis,
     mass m_i and axial moment of inertia I_i from Table 1; transverse inertia
     I_i/2 + m_i L_i^2/12; centre of mass at L_i/2. -->
<robot name="paper-arm">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="300" velocity="3.0"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="2.01"/>
      <inertia ixx="0.024175" ixy="0" ixz="0" iyy="0.024175" iyz="0" izz="0.045"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="300" velocity="3.0"/>
    <dynamics damping="0.4" friction="0"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 0.195" rpy="0 0 0"/>
      <mass value="4.3"/>
      <inertia ixx="0.2695025" ixy="0" ixz="0" iyy="0.2695025" iyz="0" izz="0.43"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0.39" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="200" velocity="3.0"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0 0 0.265" rpy="0 0 0"/>
      <mass value="7.73"/>
      <inertia ixx="0.1844464167" ixy="0" ixz="0" iyy="0.1844464167" iyz="0" izz="0.007"/>
    </inertial>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0 0 0.53" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="100" velocity="3.0"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0 0 0.265" rpy="0 0 0"/>
      <mass value="6.64"/>
      <inertia ixx="0.1589313333" ixy="0" ixz="0" iyy="0.1589313333" iyz="0" izz="0.007"/>
    </inertial>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0.53" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="50" velocity="3.0"/>
    <dynamics damping="0.4" friction="0"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0 0 0.195" rpy="0 0 0"/>
      <mass value="4.3"/>
      <inertia ixx="0.2045025" ixy="0" ixz="0" iyy="0.2045025" iyz="0" izz="0.3"/>
    </inertial>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0.39" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="20" velocity="3.0"/>
    <dynamics damping="0.3" friction="0"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="2.01"/>
      <inertia ixx="0.024175" ixy="0" ixz="0" iyy="0.024175" iyz="0" izz="0.045"/>
    </inertial>
  </link>
  <link name="tool0"/>
  <joint name="tool_joint" type="fixed">
    <parent link="link6"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>
</robot>
