<?xml version="1.0"?>
<!-- The single-DOF roll rig of rollflap_ros. REP 103: x forward (the roll axis), y left, z up.
     body_roll: + is a right bank. Both wing joints are "down-stroke positive": the right wing's axis is +x,
     the left wing's -x. Wing angles are measured from the stroke-start pose (wings up at 80 deg). -->
<robot name="rollflap_rig">
  <material name="frame"><color rgba="0.4 0.4 0.4 1"/></material>
  <material name="body"><color rgba="0.2 0.4 0.8 1"/></material>
  <material name="wing"><color rgba="0.9 0.6 0.2 0.8"/></material>

  <link name="base_link">
    <visual><origin xyz="-0.15 0 -0.15"/><geometry><box size="0.02 0.02 0.3"/></geometry><material name="frame"/></visual>
  </link>

  <link name="body">
    <inertial><mass value="0.2"/><inertia ixx="2e-4" ixy="0" ixz="0" iyy="5e-4" iyz="0" izz="5e-4"/></inertial>
    <visual><geometry><box size="0.2 0.04 0.04"/></geometry><material name="body"/></visual>
  </link>
  <joint name="body_roll" type="continuous">
    <parent link="base_link"/><child link="body"/><axis xyz="1 0 0"/>
  </joint>

  <!-- Stroke-start pose: each wing raised 80 deg above the horizontal. -->
  <link name="right_wing">
    <visual><origin xyz="0 -0.12 0"/><geometry><box size="0.08 0.24 0.002"/></geometry><material name="wing"/></visual>
  </link>
  <joint name="right_wing_flap" type="revolute">
    <parent link="body"/><child link="right_wing"/>
    <origin xyz="0 -0.02 0.02" rpy="-1.3962634 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.17453292519943295" upper="2.9" effort="1.0" velocity="60.0"/>
  </joint>

  <link name="left_wing">
    <visual><origin xyz="0 0.12 0"/><geometry><box size="0.08 0.24 0.002"/></geometry><material name="wing"/></visual>
  </link>
  <joint name="left_wing_flap" type="revolute">
    <parent link="body"/><child link="left_wing"/>
    <origin xyz="0 0.02 0.02" rpy="1.3962634 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.17453292519943295" upper="2.9" effort="1.0" velocity="60.0"/>
  </joint>
</robot>
