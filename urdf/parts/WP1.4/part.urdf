<?xml version="1.0"?>
<!-- WP1.4 (WP1), generator seed 0. Written by the command
     "cell parts generate"; do not edit. -->
<robot name="WP1.4">
  <link name="part">
    <contact>
      <lateral_friction value="0.8"/>
      <rolling_friction value="0.005"/>
      <spinning_friction value="0.001"/>
    </contact>
    <inertial>
      <origin xyz="0.000000000 0.000000000 0.000000000" rpy="0 0 0"/>
      <mass value="3.960000e-02"/>
      <inertia ixx="8.250000e-06" ixy="0.000000e+00" ixz="0.000000e+00" iyy="8.250000e-06" iyz="0.000000e+00" izz="5.940000e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="part.obj" scale="1 1 1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.030000 0.030000 0.040000"/></geometry>
    </collision>
  </link>
</robot>
