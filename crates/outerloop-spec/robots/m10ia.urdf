<?xml version="1.0"?>
<!--
  FANUC M-10iA, kinematics only (no meshes, no inertias), for outerloop.

  The joint origins, axes and limits of ROS-Industrial's fanuc_m10ia_support
  (github.com/ros-industrial/fanuc, urdf/m10ia_macro.xacro, BSD-3-Clause), expanded by hand
  (prefix empty): base_link to axis 2 0.450 m up and 0.150 m out, upper arm 0.600 m, forearm
  offset 0.200 m, axis 3 to the wrist centre 0.640 m, wrist centre to flange 0.100 m; the
  ROS-Industrial `base` frame (FANUC's world, 0.450 m above base_link), `flange` and `tool0`.
  Joint values as the ROS description has them: J3 is the URDF's own angle, not the
  controller's (FANUC couples J2 and J3 in its display; ROS-Industrial's driver converts).
  Licence of this file: BSD-3-Clause, as its source (Copyright (c) 2013, TU Delft Robotics
  Institute and the ROS-Industrial contributors).
-->
<robot name="m10ia">
  <link name="base_link"/>
  <link name="link_1"/>
  <link name="link_2"/>
  <link name="link_3"/>
  <link name="link_4"/>
  <link name="link_5"/>
  <link name="link_6"/>
  <link name="flange"/>
  <link name="tool0"/>
  <link name="base"/>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.450" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="0" velocity="3.67"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.150 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.57" upper="2.79" effort="0" velocity="3.32"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.600" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14" upper="4.61" effort="0" velocity="3.67"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 0 0.200" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-3.31" upper="3.31" effort="0" velocity="6.98"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0.640 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.31" upper="3.31" effort="0" velocity="6.98"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0.100 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-6.28" upper="6.28" effort="0" velocity="10.47"/>
  </joint>
  <joint name="base_link-base" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0.450" rpy="0 0 0"/>
  </joint>
  <joint name="joint_6-flange" type="fixed">
    <parent link="link_6"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="link_6-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="3.141592653589793 -1.5707963267948966 0"/>
  </joint>
</robot>
