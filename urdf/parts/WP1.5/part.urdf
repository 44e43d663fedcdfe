<?xml version="1.0"?>
<!-- WP1.5 (WP1), generator seed 0. Written by the command
     "cell parts generate"; do not edit. -->
<robot name="WP1.5">
  <link name="part">
    <contact>
      <lateral_friction value="0.8"/>
      <rolling_friction value="0.005"/>
      <spinning_friction value="0.001"/>
    </contact>
    <inertial>
      <origin xyz="0.000000000 0.000000000 0.000000000" rpy="0 0 0"/>
      <mass value="2.940762e-02"/>
      <inertia ixx="5.163489e-06" ixy="0.000000e+00" ixz="0.000000e+00" iyy="5.163489e-06" iyz="0.000000e+00" izz="4.322921e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="part.obj" scale="1 1 1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="part.obj" scale="1 1 1"/></geometry>
    </collision>
  </link>
</robot>
