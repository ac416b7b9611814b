<?xml version="1.0"?>
<!-- Borinot platform without limb. Inertial values of hidro-iri/hidro_robots
     robots/borinot/borinot.urdf (HEAD 6cc6453); rotor links are added by the platform file.
     Collision box 0.4 x 0.4 x 0.3 m as in that URDF. -->
<robot name="borinot_platform">
  <link name="borinot__base_link">
    <inertial>
      <origin xyz="0 0 0.0341" rpy="0 0 0"/>
      <mass value="2.049"/>
      <inertia ixx="0.017598" ixy="0" ixz="0" iyy="0.017957" iyz="0" izz="0.029599"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.4 0.4 0.3"/></geometry>
    </collision>
  </link>
</robot>
