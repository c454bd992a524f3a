<?xml version="1.0"?>
<!-- The paper's rigid two-link arm (control-law.md §0.2, "as in Spong 1992") as a URDF:
     m = (10, 5) kg, l = (1, 1) m, centres of mass at the link midpoints, uniform-rod
     inertias I = m l^2 / 12 about the joint axis. The arm moves in the vertical x-z plane:
     both joints turn about -y, so q = 0 is horizontal along +x and a positive angle lifts
     the link against gravity (-z), as the closed-form g(q) = (a4 cos q1 + a5 cos(q1+q2), ...)
     has it. The rods are thin: the inertia about the link's own axis (ixx) is zero. -->
<robot name="paper_2link">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit effort="300.0" lower="-3.14159" upper="3.14159" velocity="10.0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.8333333333333334" iyz="0.0" izz="0.8333333333333334"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit effort="150.0" lower="-3.14159" upper="3.14159" velocity="10.0"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.4166666666666667" iyz="0.0" izz="0.4166666666666667"/>
    </inertial>
  </link>
</robot>
