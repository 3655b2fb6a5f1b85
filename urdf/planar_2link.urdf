<?xml version="1.0"?>
<!-- Hand-written 2-link planar arm in the vertical x-z plane (axes along y).
     Link 1: 0.4 m, 2 kg; link 2: 0.3 m, 1 kg; uniform rods (I = m l^2 / 12 about the COM). -->
<robot name="planar_2link">
  <link name="base">
    <inertial><origin xyz="0 0 0"/><mass value="5.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <link name="link1">
    <inertial><origin xyz="0.2 0 0"/><mass value="2.0"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.02717" iyz="0" izz="0.02717"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.15 0 0"/><mass value="1.0"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0076" iyz="0" izz="0.0076"/></inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="link1"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" effort="40.0" velocity="3.0"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="0.4 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="20.0" velocity="3.0"/>
  </joint>
</robot>
