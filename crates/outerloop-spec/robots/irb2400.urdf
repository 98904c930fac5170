<?xml version="1.0"?>
<!--
  ABB IRB 2400, kinematics only (no meshes, no inertias), for outerloop.

  The joint origins, axes and limits of ROS-Industrial's abb_irb2400_support
  (github.com/ros-industrial/abb, urdf/irb2400_macro.xacro, Apache-2.0), expanded by hand:
  base to axis 2 0.1 m out and 0.615 m up, upper arm 0.705 m, forearm offset 0.135 m, axis 3 to
  the wrist centre 0.755 m, wrist centre to flange 0.085 m. Base link `base_link` (the
  controller's base frame), tip `tool0` (the flange, z out of it). Meshes and inertias are left
  out.
  Licence of this file: Apache-2.0, as its source.
-->
<robot name="irb2400">
  <link name="base_link"/>
  <link name="link_1"/>
  <link name="link_2"/>
  <link name="link_3"/>
  <link name="link_4"/>
  <link name="link_5"/>
  <link name="link_6"/>
  <link name="tool0"/>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="0" velocity="2.618"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.1 0 0.615" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.7453" upper="1.9199" effort="0" velocity="2.618"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.705" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0472" upper="1.1345" effort="0" velocity="2.618"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0.258 0 0.135" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.49" upper="3.49" effort="0" velocity="6.2832"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0.497 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="0" velocity="6.2832"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0.085 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.9813" upper="6.9813" effort="0" velocity="7.854"/>
  </joint>
  <joint name="joint_6-tool0" type="fixed">
    <parent link="link_6"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 1.57079632679 0"/>
  </joint>
</robot>
