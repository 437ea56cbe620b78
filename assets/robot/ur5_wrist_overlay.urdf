<?xml version="1.0"?>
<!-- mem-maniskill overlay for the UR5 of example-robot-data: a Robotiq-2F-85-sized pusher
     and a RealSense-sized RGB-D camera, both rigid on the wrist flange. Merged into the UR5
     URDF at run time by mem_maniskill.envs.ur5 (which replaces the flange frame tool0).
     gripper frame = UR tool0: z out of the flange. camera_link: SAPIEN camera convention
     (x forward along the optical axis, z up), 5.5 cm off the gripper axis. -->
<robot name="ur5_mem_overlay">
  <joint name="flange_gripper_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="gripper"/>
    <origin rpy="-1.57079632679 0 0" xyz="0 0.0823 0"/>
  </joint>
  <link name="gripper">
    <inertial>
      <mass value="0.9"/>
      <origin xyz="0 0 0.07"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.001"/>
    </inertial>
    <!-- coupling + gripper body -->
    <visual><origin xyz="0 0 0.06"/><geometry><box size="0.090 0.065 0.100"/></geometry>
      <material name="gripper_grey"><color rgba="0.25 0.25 0.28 1"/></material></visual>
    <collision><origin xyz="0 0 0.06"/><geometry><box size="0.090 0.065 0.100"/></geometry></collision>
    <!-- two fingers, open at 85 mm -->
    <visual><origin xyz="0.035 0 0.135"/><geometry><box size="0.020 0.025 0.050"/></geometry>
      <material name="finger_black"><color rgba="0.08 0.08 0.08 1"/></material></visual>
    <collision><origin xyz="0.035 0 0.135"/><geometry><box size="0.020 0.025 0.050"/></geometry></collision>
    <visual><origin xyz="-0.035 0 0.135"/><geometry><box size="0.020 0.025 0.050"/></geometry>
      <material name="finger_black"/></visual>
    <collision><origin xyz="-0.035 0 0.135"/><geometry><box size="0.020 0.025 0.050"/></geometry></collision>
    <!-- camera housing (RealSense-sized) beside the gripper body -->
    <visual><origin xyz="0 -0.0525 0.065"/><geometry><box size="0.090 0.025 0.025"/></geometry>
      <material name="camera_dark"><color rgba="0.12 0.12 0.14 1"/></material></visual>
    <collision><origin xyz="0 -0.0525 0.065"/><geometry><box size="0.090 0.025 0.025"/></geometry></collision>
  </link>
  <!-- push_tip: between the finger tips, 1 cm above their ends; the tool point of pushes -->
  <joint name="gripper_push_tip_joint" type="fixed">
    <parent link="gripper"/>
    <child link="push_tip"/>
    <origin xyz="0 0 0.15"/>
  </joint>
  <link name="push_tip">
    <inertial>
      <mass value="0.01"/>
      <origin xyz="0 0 0"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
  </link>
  <joint name="gripper_camera_joint" type="fixed">
    <parent link="gripper"/>
    <child link="camera_link"/>
    <origin rpy="1.57079632679 -1.57079632679 0" xyz="0 -0.0525 0.078"/>
  </joint>
  <link name="camera_link">
    <inertial>
      <mass value="0.05"/>
      <origin xyz="0 0 0"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/>
    </inertial>
  </link>
</robot>
