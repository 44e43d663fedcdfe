<?xml version="1.0"?>
<!-- WP2.3 (WP2), generator seed 0. Written by the command
     "cell parts generate"; do not edit. -->
<robot name="WP2.3">
  <link name="part">
    <contact>
      <lateral_friction value="0.8"/>
      <rolling_friction value="0.005"/>
      <spinning_friction value="0.001"/>
    </contact>
    <inertial>
      <origin xyz="0.000000000 0.000000000 0.000000000" rpy="0 0 0"/>
      <mass value="5.645700e-02"/>
      <inertia ixx="1.334738e-05" ixy="0.000000e+00" ixz="0.000000e+00" iyy="1.496581e-05" iyz="0.000000e+00" izz="1.743580e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="part.obj" scale="1 1 1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.045000 0.041000 0.034000"/></geometry>
    </collision>
  </link>
</robot>
