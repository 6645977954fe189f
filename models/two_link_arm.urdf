<?xml version="1.0"?>
<!--
  The 2-link planar arm of the paper (Section IV), all SI units:
  l1 = l2 = 1 m, lc1 = lc2 = 0.5 m, m1 = m2 = 5 kg, Izz = 1 kg m^2 about each
  link's centre of mass. Both joints turn about axes normal to the vertical
  plane of motion (world x-z); q1 is measured from the horizontal, q2 relative
  to link 1, so that the textbook expressions of M(q) and G(q) hold with
  "up" = +z. Each link frame is rotated so that its local z axis is the joint
  axis (world -y): the URDF's izz is the paper's Izz. Viscous and Coulomb joint
  friction are NOT modelled here (Drake ignores <dynamics friction>); they are
  applied by drake_fdi.JointFriction.
-->
<robot name="two_link_arm">
  <link name="world"/>

  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="1.0" iyz="0" izz="1.0"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.06 0.06"/></geometry>
      <material name="steel"><color rgba="0.55 0.6 0.7 1"/></material>
    </visual>
  </link>

  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="1.0" iyz="0" izz="1.0"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.05 0.05"/></geometry>
      <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
  </link>

  <!-- rpy = (pi/2, 0, 0): child z = world -y (joint axis), child y = world +z (up). -->
  <joint name="J1" type="continuous">
    <parent link="world"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <joint name="J2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <transmission type="SimpleTransmission" name="J1_transmission">
    <actuator name="J1_motor"/>
    <joint name="J1"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
  <transmission type="SimpleTransmission" name="J2_transmission">
    <actuator name="J2_motor"/>
    <joint name="J2"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
