<?xml version="1.0"?>
<!-- Test fixture: a 1-DOF rotor. The joint axis is vertical (parallel to
     gravity) and the centre of mass lies on it, so gravity and the velocity
     terms vanish and the plant is exactly  J q'' = tau + tau_d  with
     J = izz = 0.05 kg m^2 and no friction (b = 1/J = 20). -->
<robot name="rotor">
  <link name="base_link"/>
  <joint name="axis" type="revolute">
    <parent link="base_link"/>
    <child link="disc"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1000" upper="1000" effort="0" velocity="0"/>
    <dynamics damping="0"/>
  </joint>
  <link name="disc">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.05"/>
    </inertial>
  </link>
</robot>
