<?xml version="1.0"?>
<!-- Test fixture: a 2-joint arm whose links carry visual and collision geometry
     given as package:// mesh references (the files do not exist), plus the
     material, transmission and gazebo elements that real URDFs contain. -->
<robot name="mesh-arm">
  <material name="grey">
    <color rgba="0.6 0.6 0.6 1"/>
  </material>
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://no_such_description/meshes/visual/base.dae"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <geometry><mesh filename="package://no_such_description/meshes/collision/base.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
    <inertial>
      <mass value="5.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>
    </inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base_link"/>
    <child link="upper"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="2"/>
    <dynamics damping="0.1" friction="0"/>
  </joint>
  <link name="upper">
    <visual>
      <geometry><mesh filename="package://no_such_description/meshes/visual/upper.dae"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <geometry><mesh filename="package://no_such_description/meshes/collision/upper.stl"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.002"/>
    </inertial>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper"/>
    <child link="fore"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="30" velocity="2"/>
    <dynamics damping="0.05" friction="0"/>
  </joint>
  <link name="fore">
    <visual>
      <geometry><mesh filename="package://no_such_description/meshes/visual/fore.dae"/></geometry>
    </visual>
    <collision>
      <geometry><cylinder radius="0.03" length="0.25"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.12" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <transmission name="shoulder_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="shoulder_motor"><mechanicalReduction>100</mechanicalReduction></actuator>
  </transmission>
  <gazebo reference="upper">
    <material>Gazebo/Grey</material>
  </gazebo>
</robot>
