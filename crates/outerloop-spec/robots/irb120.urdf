<?xml version="1.0"?>
<!--
  ABB IRB 120-3/0.6, kinematics only (no meshes, no inertias), for outerloop.

  Written for this project from ABB's product specification of the IRB 120 (document
  3HAC035960-001: base to axis 2 0.290 m, upper arm 0.270 m, forearm offset 0.070 m, axis 3 to
  the wrist centre 0.302 m, wrist centre to flange 0.072 m; axis working ranges A1 +-165,
  A2 +-110, A3 -110/+70, A4 +-160, A5 +-120, A6 +-400 deg; maximum speeds 250, 250, 250, 320,
  320, 420 deg/s), in the joint layout of the ROS-Industrial support package
  (abb_experimental / abb_irb120_support, BSD/Apache): all joints at zero with the upper arm
  vertical and the forearm horizontal, joint values as the controller shows them. Base link
  `base_link` (the controller's base frame), tip `tool0` (the mounting flange, z out of it).
  Licence of this file: the project's (see the repository's LICENSE).
-->
<robot name="irb120">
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
    <limit lower="-2.8797932657906435" upper="2.8797932657906435" effort="0" velocity="4.363323129985824"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0 0 0.29" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.9198621771937625" upper="1.9198621771937625" effort="0" velocity="4.363323129985824"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.27" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.9198621771937625" upper="1.2217304763960306" effort="0" velocity="4.363323129985824"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 0 0.07" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.792526803190927" upper="2.792526803190927" effort="0" velocity="5.585053606381854"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0.302 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="0" velocity="5.585053606381854"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0.072 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.981317007977318" upper="6.981317007977318" effort="0" velocity="7.330382858376184"/>
  </joint>
  <joint name="joint_6-tool0" type="fixed">
    <parent link="link_6"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
</robot>
