<?xml version="1.0"?>
<!-- A 12-joint serial revolute chain (test and benchmark fixture, made-up parameters): the longer
     chain of the scaling benchmark. Alternating axes (one unaligned), rotated joint origins, centres
     of mass off the axes and rotated inertial frames, so that every term of D(q) is present. -->
<robot name="chain12">
  <link name="base_link"/>
  <joint name="j1" type="revolute">
    <parent link="base_link"/>
    <child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="200" velocity="3.0"/>
    <dynamics damping="0.3"/>
  </joint>
  <link name="l1">
    <inertial>
      <origin xyz="0.01 0 0.125" rpy="0.05 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.023333333" ixy="0.0001" ixz="0" iyy="0.023333333" iyz="0" izz="0.005"/>
    </inertial>
  </link>
  <joint name="j2" type="revolute">
    <parent link="l1"/>
    <child link="l2"/>
    <origin xyz="0.01 0 0.3" rpy="0 0 0.2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="150" velocity="3.0"/>
    <dynamics damping="0.24"/>
  </joint>
  <link name="l2">
    <inertial>
      <origin xyz="0.01 0.005 0.1125" rpy="0.05 0.03 0"/>
      <mass value="3.2"/>
      <inertia ixx="0.0152298" ixy="8e-05" ixz="0" iyy="0.0152298" iyz="0" izz="0.0034596"/>
    </inertial>
  </link>
  <joint name="j3" type="revolute">
    <parent link="l2"/>
    <child link="l3"/>
    <origin xyz="0.02 0 0.27" rpy="0.1 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.0" upper="3.0" effort="112.5" velocity="3.0"/>
    <dynamics damping="0.192"/>
  </joint>
  <link name="l3">
    <inertial>
      <origin xyz="0.01 0 0.10125" rpy="0.05 0.06 0"/>
      <mass value="2.56"/>
      <inertia ixx="0.0099448832" ixy="6.4e-05" ixz="0" iyy="0.0099448832" iyz="0" izz="0.0023937664"/>
    </inertial>
  </link>
  <joint name="j4" type="revolute">
    <parent link="l3"/>
    <child link="l4"/>
    <origin xyz="0 0 0.243" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="84.38" velocity="3.0"/>
    <dynamics damping="0.1536"/>
  </joint>
  <link name="l4">
    <inertial>
      <origin xyz="0.01 0.005 0.091125" rpy="0.05 0 0"/>
      <mass value="2.048"/>
      <inertia ixx="0.0064968514" ixy="5.12e-05" ixz="0" iyy="0.0064968514" iyz="0" izz="0.0016562949"/>
    </inertial>
  </link>
  <joint name="j5" type="revolute">
    <parent link="l4"/>
    <child link="l5"/>
    <origin xyz="0.01 0 0.2187" rpy="1.570796325 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="63.28" velocity="3.0"/>
    <dynamics damping="0.1229"/>
  </joint>
  <link name="l5">
    <inertial>
      <origin xyz="0.01 0 0.0820125" rpy="0.05 0.03 0"/>
      <mass value="1.6384"/>
      <inertia ixx="0.004246332" ixy="4.096e-05" ixz="0" iyy="0.004246332" iyz="0" izz="0.0011460235"/>
    </inertial>
  </link>
  <joint name="j6" type="revolute">
    <parent link="l5"/>
    <child link="l6"/>
    <origin xyz="0.02 0 0.19683" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.0" upper="3.0" effort="47.46" velocity="3.0"/>
    <dynamics damping="0.0983"/>
  </joint>
  <link name="l6">
    <inertial>
      <origin xyz="0.01 0.005 0.0738113" rpy="0.05 0.06 0"/>
      <mass value="1.31072"/>
      <inertia ixx="0.0027767898" ixy="3.277e-05" ixz="0" iyy="0.0027767898" iyz="0" izz="0.00079295661"/>
    </inertial>
  </link>
  <joint name="j7" type="revolute">
    <parent link="l6"/>
    <child link="l7"/>
    <origin xyz="0 0 0.177147" rpy="0 0.15 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.0" upper="3.0" effort="35.6" velocity="3.0"/>
    <dynamics damping="0.07864"/>
  </joint>
  <link name="l7">
    <inertial>
      <origin xyz="0.01 0 0.0664301" rpy="0.05 0 0"/>
      <mass value="1.04858"/>
      <inertia ixx="0.0018167731" ixy="2.621e-05" ixz="0" iyy="0.0018167731" iyz="0" izz="0.00054866254"/>
    </inertial>
  </link>
  <joint name="j8" type="revolute">
    <parent link="l7"/>
    <child link="l8"/>
    <origin xyz="0.01 0 0.159432" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="26.7" velocity="3.0"/>
    <dynamics damping="0.06291"/>
  </joint>
  <link name="l8">
    <inertial>
      <origin xyz="0.01 0.005 0.0597871" rpy="0.05 0.03 0"/>
      <mass value="0.838861"/>
      <inertia ixx="0.0011893176" ixy="2.097e-05" ixz="0" iyy="0.0011893176" iyz="0" izz="0.00037963058"/>
    </inertial>
  </link>
  <joint name="j9" type="revolute">
    <parent link="l8"/>
    <child link="l9"/>
    <origin xyz="0.02 0 0.143489" rpy="-1.570796325 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="20.02" velocity="3.0"/>
    <dynamics damping="0.05033"/>
  </joint>
  <link name="l9">
    <inertial>
      <origin xyz="0.01 0 0.0538084" rpy="0.05 0.06 0"/>
      <mass value="0.671089"/>
      <inertia ixx="0.0007790145" ixy="1.678e-05" ixz="0" iyy="0.0007790145" iyz="0" izz="0.00026267399"/>
    </inertial>
  </link>
  <joint name="j10" type="revolute">
    <parent link="l9"/>
    <child link="l10"/>
    <origin xyz="0 0 0.12914" rpy="0 0 0.3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="15.02" velocity="3.0"/>
    <dynamics damping="0.04027"/>
  </joint>
  <link name="l10">
    <inertial>
      <origin xyz="0.01 0.005 0.0484276" rpy="0.05 0 0"/>
      <mass value="0.536871"/>
      <inertia ixx="0.00051056971" ixy="1.342e-05" ixz="0" iyy="0.00051056971" iyz="0" izz="0.00018174939"/>
    </inertial>
  </link>
  <joint name="j11" type="revolute">
    <parent link="l10"/>
    <child link="l11"/>
    <origin xyz="0.01 0 0.116226" rpy="0 0 0"/>
    <axis xyz="0.6 0 0.8"/>
    <limit lower="-3.0" upper="3.0" effort="11.26" velocity="3.0"/>
    <dynamics damping="0.03221"/>
  </joint>
  <link name="l11">
    <inertial>
      <origin xyz="0.01 0 0.0435848" rpy="0.05 0.03 0"/>
      <mass value="0.429497"/>
      <inertia ixx="0.00033484039" ixy="1.074e-05" ixz="0" iyy="0.00033484039" iyz="0" izz="0.00012575604"/>
    </inertial>
  </link>
  <joint name="j12" type="revolute">
    <parent link="l11"/>
    <child link="l12"/>
    <origin xyz="0.02 0 0.104604" rpy="0.2 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="8.447" velocity="3.0"/>
    <dynamics damping="0.02577"/>
  </joint>
  <link name="l12">
    <inertial>
      <origin xyz="0.01 0.005 0.0392263" rpy="0.05 0.06 0"/>
      <mass value="0.343597"/>
      <inertia ixx="0.00021973818" ixy="8.59e-06" ixz="0" iyy="0.00021973818" iyz="0" izz="8.7013118e-05"/>
    </inertial>
  </link>
</robot>
