<?xml version="1.0" encoding="utf-8"?>
<!--
  Universal Robots UR5e: a plain URDF (no meshes, no ros2_control tags) for robot_hinf_control.

  Every number is Universal Robots' published UR5e data, from the repository
  UniversalRobots/Universal_Robots_ROS2_Description (BSD-3-Clause, its licence text is
  robot_hinf_control/urdf/LICENSE.universal-robots), release 2.4.5 (commit 2221ec0):

  * joint <origin>s: config/ur5e/default_kinematics.yaml (x y z, roll pitch yaw of
    shoulder, upper_arm, forearm, wrist_1, wrist_2, wrist_3), verbatim, as urdf/ur_macro.xacro
    places them (shoulder_pan_joint .. wrist_3_joint, every <axis> 0 0 1);
  * <limit>s: config/ur5e/joint_limits.yaml (max_effort; min/max_position and max_velocity,
    given there in degrees, converted to radians: +-360 deg, elbow +-180 deg, 180 deg/s);
  * <inertial>s: config/ur5e/physical_parameters.yaml (inertia_parameters: the masses,
    center_of_mass as the <origin xyz>, rotation as the <origin rpy>, tensor as <inertia>),
    as urdf/ur_macro.xacro applies them; base_link_inertia's from ur_macro.xacro's
    cylinder_inertial (urdf/inc/ur_common.xacro: ixx = iyy = 0.0833333 m (3 r^2 + l^2),
    izz = m r^2 / 2) with base_mass 4.0, radius 0.06, length 0.05 (fixed to the world, so
    it does not enter the dynamics);
  * the fixed frames of ur_macro.xacro: base_link -> base_link_inertia (rpy 0 0 pi),
    wrist_3_link -> ft_frame (rpy pi 0 0), base_link -> base (UR's base coordinates, rpy
    0 0 pi), wrist_3_link -> flange (rpy 0 -pi/2 -pi/2), flange -> tool0 (rpy pi/2 0 pi/2).

  Checked (test/test_urdf_model.py): forward kinematics from base to tool0 equals the UR5e
  DH table (d1 = 0.1625, a2 = -0.425, a3 = -0.3922, d4 = 0.1333, d5 = 0.0997, d6 = 0.0996)
  to 1e-9, and every body's pseudo-inertia is positive definite.
-->
<robot name="ur5e">
  <link name="base_link"/>
  <link name="base_link_inertia">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.00443333156" ixy="0.0" ixz="0.0" iyy="0.00443333156" iyz="0.0" izz="0.0072"/>
    </inertial>
  </link>
  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0.0 -0.00193 -0.02561" rpy="0 0 0"/>
      <mass value="3.761"/>
      <inertia ixx="0.010267499999999999" ixy="0.0" ixz="0.0" iyy="0.010267499999999999" iyz="0.0" izz="0.00666"/>
    </inertial>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="150.0" velocity="3.141592653589793" lower="-6.283185307179586" upper="6.283185307179586"/>
  </joint>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="-0.2125 0.0 0.11336" rpy="0 1.570796326794897 0"/>
      <mass value="8.058"/>
      <inertia ixx="0.13388583541666665" ixy="0.0" ixz="0.0" iyy="0.13388583541666665" iyz="0.0" izz="0.0151074"/>
    </inertial>
  </link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.570796327 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="150.0" velocity="3.141592653589793" lower="-6.283185307179586" upper="6.283185307179586"/>
  </joint>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.2422 0.0 0.0265" rpy="0 1.570796326794897 0"/>
      <mass value="2.846"/>
      <inertia ixx="0.03120936758333333" ixy="0.0" ixz="0.0" iyy="0.03120936758333333" iyz="0.0" izz="0.004095"/>
    </inertial>
  </link>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="150.0" velocity="3.141592653589793" lower="-3.141592653589793" upper="3.141592653589793"/>
  </joint>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0.0 -0.01634 -0.0018" rpy="0 0 0"/>
      <mass value="1.37"/>
      <inertia ixx="0.0025599" ixy="0.0" ixz="0.0" iyy="0.0025599" iyz="0.0" izz="0.0021942"/>
    </inertial>
  </link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0.1333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="28.0" velocity="3.141592653589793" lower="-6.283185307179586" upper="6.283185307179586"/>
  </joint>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0.0 0.01634 -0.0018" rpy="0 0 0"/>
      <mass value="1.3"/>
      <inertia ixx="0.0025599" ixy="0.0" ixz="0.0" iyy="0.0025599" iyz="0.0" izz="0.0021942"/>
    </inertial>
  </link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.0997 -2.044881182297852e-11" rpy="1.570796327 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="28.0" velocity="3.141592653589793" lower="-6.283185307179586" upper="6.283185307179586"/>
  </joint>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0.0 0.0 -0.001159" rpy="0 0 0"/>
      <mass value="0.365"/>
      <inertia ixx="9.890414008333333e-05" ixy="0.0" ixz="0.0" iyy="9.890414008333333e-05" iyz="0.0" izz="0.0001321171875"/>
    </inertial>
  </link>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.09959999999999999 -2.042830148012698e-11" rpy="1.570796326589793 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit effort="28.0" velocity="3.141592653589793" lower="-6.283185307179586" upper="6.283185307179586"/>
  </joint>
  <link name="ft_frame"/>
  <joint name="wrist_3_link-ft_frame" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="ft_frame"/>
    <origin xyz="0 0 0" rpy="3.141592653589793 0 0"/>
  </joint>
  <link name="base"/>
  <joint name="base_link-base_fixed_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <link name="flange"/>
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>
  <link name="tool0"/>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
  </joint>
</robot>
