<?xml version="1.0"?>
<!--
  Phantom Omni, the three actuated joints of the paper's model (Table 1 of
  Shen, Pan & Bauer; parameters from Shen & Pan 2019).

  This is a *dynamic equivalent*: the inertials are chosen so that Pinocchio's
  M(q), C(q, qd) and g(q) equal the paper's closed form with theta1..theta6 and
  g = 9.8 (checked by `noisesel check-model urdf/phantom_omni.urdf`).
  The derivation of every number below is in docs/model.md.  In short:

    d  = theta4 / theta6 = 1/13 m   (joint 2 -> joint 3; NOT l2 = 0.135 m)
    m3 = 0.08 kg,   r3 = theta6 / m3 = 0.065 m
    m2 = (theta5 - m3 d) / r2,  r2 = d / 2
    links 2 and 3 are thin plates in the plane spanned by the link axis (x)
    and the joint axis (y), so Izz = Ixx + Iyy about their centres of mass.

  Conventions (paper section 4):
    q1  base yaw about the vertical z axis;
    q2  elevation of link 2 above the horizontal (gravity torque ~ cos q2);
    q3  angle of link 3 relative to link 2 (appears as c23 = cos(q2 + q3)).
  Joints 2 and 3 turn about -y so that a positive angle lifts the link.
  The limits are the section-4 physical ranges.  Effort and velocity limits
  are nominal device figures, not taken from the paper.
-->
<robot name="phantom_omni">
  <link name="base"/>

  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.0471975511965979" upper="1.0471975511965979" effort="0.5" velocity="10.0"/>
  </joint>

  <!-- Link 1 turns about its own (vertical) axis only: only Izz matters.
       Izz = theta1 - Ixx(link2) - Ixx(link3). -->
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.0035"/>
    </inertial>
  </link>

  <!-- l1 = 0: joint 2 lies on the axis of joint 1. -->
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="1.79" effort="0.5" velocity="10.0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.038461538461538464 0 0" rpy="0 0 0"/>
      <mass value="0.0766"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.006413313609467455" iyz="0" izz="0.006513313609467455"/>
    </inertial>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.07692307692307693 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.45" upper="-0.25" effort="0.5" velocity="10.0"/>
  </joint>

  <link name="link3">
    <inertial>
      <origin xyz="0.065 0 0" rpy="0 0 0"/>
      <mass value="0.08"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.007662" iyz="0" izz="0.007762"/>
    </inertial>
  </link>

  <!-- Tool tip at l3 = 0.130 m along link 3.  Because joint 3 sits at
       d = 1/13 m rather than l2 = 0.135 m, Cartesian tip positions of this
       model are not those of the physical device; see docs/model.md. -->
  <joint name="tip_joint" type="fixed">
    <parent link="link3"/>
    <child link="tip"/>
    <origin xyz="0.130 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>

