<?xml version="1.0"?>
<!--
  A 2 t class mini-excavator (Bobcat E20 / Kubota U17 class), side view in the x-z plane:
  x forward, y left, z up, origin on the ground under the swing centre.

  Every number, its source or the estimate it is, and the inertia computations are in
  excavator_urdf/README.md. Inertias are those of solid boxes of the link's mass
  (I = m (b^2 + c^2) / 12 about the box centre).

  Joint angles: boom, arm and bucket turn about -y, so a positive angle is counter-clockwise
  in the side view (boom up, arm out, bucket open). Their limits follow from the cylinder
  strokes and the pin geometry (excavator_urdf/README.md, "Joint limits"); the plant checks
  that they agree with fixtures/plants/excavator.toml.

  The *_pin links are the cylinder attachment points (fixed child links, so URDF readers
  keep them); fixtures/plants/excavator.toml names them per cylinder.
-->
<robot name="mini_excavator_2t">
  <material name="yellow"><color rgba="0.95 0.70 0.05 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="steel"><color rgba="0.6 0.6 0.65 1"/></material>

  <!-- undercarriage: tracks, frame, blade; 900 kg -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="900"/>
      <inertia ixx="138.75" ixy="0" ixz="0" iyy="204.0" iyz="0" izz="318.75"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><box size="1.6 1.3 0.4"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><box size="1.6 1.3 0.4"/></geometry>
    </collision>
  </link>

  <!-- upper structure: turntable, engine, counterweight, cab; 620 kg -->
  <link name="upper_structure">
    <inertial>
      <origin xyz="-0.15 0 0.275" rpy="0 0 0"/>
      <mass value="620"/>
      <inertia ixx="78.146" ixy="0" ixz="0" iyy="102.946" iyz="0" izz="149.833"/>
    </inertial>
    <visual>
      <origin xyz="-0.15 0 0.275" rpy="0 0 0"/>
      <geometry><box size="1.3 1.1 0.55"/></geometry>
      <material name="yellow"/>
    </visual>
    <visual>
      <origin xyz="-0.05 0.25 1.05" rpy="0 0 0"/>
      <geometry><box size="0.9 0.6 1.0"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="-0.15 0 0.275" rpy="0 0 0"/>
      <geometry><box size="1.3 1.1 0.55"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.05 0.25 1.05" rpy="0 0 0"/>
      <geometry><box size="0.9 0.6 1.0"/></geometry>
    </collision>
  </link>

  <!-- swing: fixed by default in the plant (mechanics.fixed_joints) -->
  <joint name="swing_joint" type="revolute">
    <parent link="base_link"/>
    <child link="upper_structure"/>
    <origin xyz="0 0 0.45" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="5000" velocity="1.0"/>
  </joint>

  <!-- boom: 1.9 m pin to pin, 200 kg -->
  <link name="boom">
    <inertial>
      <origin xyz="0.95 0 0" rpy="0 0 0"/>
      <mass value="200"/>
      <inertia ixx="1.6333" ixy="0" ixz="0" iyy="61.473" iyz="0" izz="60.493"/>
    </inertial>
    <visual>
      <origin xyz="0.95 0 0" rpy="0 0 0"/>
      <geometry><box size="1.9 0.14 0.28"/></geometry>
      <material name="yellow"/>
    </visual>
    <collision>
      <origin xyz="0.95 0 0" rpy="0 0 0"/>
      <geometry><box size="1.9 0.14 0.28"/></geometry>
    </collision>
  </link>

  <joint name="boom_joint" type="revolute">
    <parent link="upper_structure"/>
    <child link="boom"/>
    <origin xyz="0.5 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.8350" upper="1.2005" effort="60000" velocity="1.0"/>
  </joint>

  <!-- arm: 1.2 m from the boom pin to the bucket pin, 0.4 m lever behind the boom pin; 120 kg -->
  <link name="arm">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="120"/>
      <inertia ixx="0.628" ixy="0" ixz="0" iyy="26.084" iyz="0" izz="25.744"/>
    </inertial>
    <visual>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <geometry><box size="1.6 0.12 0.22"/></geometry>
      <material name="yellow"/>
    </visual>
    <collision>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <geometry><box size="1.6 0.12 0.22"/></geometry>
    </collision>
  </link>

  <joint name="arm_joint" type="revolute">
    <parent link="boom"/>
    <child link="arm"/>
    <origin xyz="1.9 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.7298" upper="-0.7073" effort="40000" velocity="1.5"/>
  </joint>

  <!-- bucket: 0.6 m pivot to tip, 0.45 m wide, 60 kg -->
  <link name="bucket">
    <inertial>
      <origin xyz="0.3 0 -0.1" rpy="0 0 0"/>
      <mass value="60"/>
      <inertia ixx="1.4625" ixy="0" ixz="0" iyy="2.25" iyz="0" izz="2.8125"/>
    </inertial>
    <visual>
      <origin xyz="0.3 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.6 0.45 0.3"/></geometry>
      <material name="steel"/>
    </visual>
    <collision>
      <origin xyz="0.3 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.6 0.45 0.3"/></geometry>
    </collision>
  </link>

  <joint name="bucket_joint" type="revolute">
    <parent link="arm"/>
    <child link="bucket"/>
    <origin xyz="1.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.1109" upper="-0.1904" effort="15000" velocity="2.0"/>
  </joint>

  <!-- bucket teeth (tip), for reach and dig-depth checks and the later soil model -->
  <link name="bucket_tip"/>
  <joint name="bucket_tip_joint" type="fixed">
    <parent link="bucket"/>
    <child link="bucket_tip"/>
    <origin xyz="0.6 0 0" rpy="0 0 0"/>
  </joint>

  <!-- cylinder pins -->
  <link name="boom_cyl_base_pin">
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.03" length="0.16"/></geometry>
      <material name="steel"/>
    </visual>
  </link>
  <joint name="boom_cyl_base_pin_joint" type="fixed">
    <parent link="upper_structure"/>
    <child link="boom_cyl_base_pin"/>
    <origin xyz="0.56 0 0.1" rpy="0 0 0"/>
  </joint>

  <link name="boom_cyl_rod_pin">
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.03" length="0.16"/></geometry>
      <material name="steel"/>
    </visual>
  </link>
  <joint name="boom_cyl_rod_pin_joint" type="fixed">
    <parent link="boom"/>
    <child link="boom_cyl_rod_pin"/>
    <origin xyz="1.1 0 -0.09" rpy="0 0 0"/>
  </joint>

  <link name="arm_cyl_base_pin">
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.025" length="0.14"/></geometry>
      <material name="steel"/>
    </visual>
  </link>
  <joint name="arm_cyl_base_pin_joint" type="fixed">
    <parent link="boom"/>
    <child link="arm_cyl_base_pin"/>
    <origin xyz="0.8 0 0.45" rpy="0 0 0"/>
  </joint>

  <link name="arm_cyl_rod_pin">
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.025" length="0.14"/></geometry>
      <material name="steel"/>
    </visual>
  </link>
  <joint name="arm_cyl_rod_pin_joint" type="fixed">
    <parent link="arm"/>
    <child link="arm_cyl_rod_pin"/>
    <origin xyz="-0.34 0 0.04" rpy="0 0 0"/>
  </joint>

  <link name="bucket_cyl_base_pin">
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.02" length="0.12"/></geometry>
      <material name="steel"/>
    </visual>
  </link>
  <joint name="bucket_cyl_base_pin_joint" type="fixed">
    <parent link="arm"/>
    <child link="bucket_cyl_base_pin"/>
    <origin xyz="0.37 0 0.29" rpy="0 0 0"/>
  </joint>

  <!-- equivalent lever: the bucket cylinder acts directly on the bucket (see README) -->
  <link name="bucket_cyl_rod_pin">
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.02" length="0.12"/></geometry>
      <material name="steel"/>
    </visual>
  </link>
  <joint name="bucket_cyl_rod_pin_joint" type="fixed">
    <parent link="bucket"/>
    <child link="bucket_cyl_rod_pin"/>
    <origin xyz="-0.2 0 0.14" rpy="0 0 0"/>
  </joint>
</robot>
