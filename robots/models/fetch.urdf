<?xml version="1.0"?>
<!--
  Kinematic model of the Fetch mobile manipulator: base_link, the prismatic torso lift and the
  7-DoF arm up to gripper_link. Kinematics only (no meshes, inertias or collision geometry).

  Every number below (joint origins, axes, limits) is copied from the public Fetch robot
  description, repository fetchrobotics/fetch_ros (read from the ZebraDevs/fetch_ros copy,
  commit 0dbc193d45f663e31f17430eb426ab60e7f81845), file fetch_description/robots/fetch.urdf,
  joints torso_lift_joint, shoulder_pan_joint, shoulder_lift_joint, upperarm_roll_joint,
  elbow_flex_joint, forearm_roll_joint, wrist_flex_joint, wrist_roll_joint and gripper_axis.
  One simplification: the torso origin's roll there is -6.123E-17 rad (a float artefact of
  pi/2 arithmetic in the generator); it is written as 0 here.
  Links carry a tiny inertia only because some URDF loaders want one on moving links.

  Limit sets: that fetch.urdf has no safety_controller element (hence no soft_lower_limit /
  soft_upper_limit) on the torso or any arm joint, so for Fetch the soft set equals the hard one
  (robots.descriptions reads both sets from this file; the PR2's soft limits come from the
  safety_controller elements of its pr2.urdf).
-->
<robot name="fetch">
  <link name="base_link"/>
  <link name="torso_lift_link"/>
  <link name="shoulder_pan_link"/>
  <link name="shoulder_lift_link"/>
  <link name="upperarm_roll_link"/>
  <link name="elbow_flex_link"/>
  <link name="forearm_roll_link"/>
  <link name="wrist_flex_link"/>
  <link name="wrist_roll_link"/>
  <link name="gripper_link"/>

  <joint name="torso_lift_joint" type="prismatic">
    <origin rpy="0 0 0" xyz="-0.086875 0 0.37743"/>
    <parent link="base_link"/>
    <child link="torso_lift_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="450.0" lower="0" upper="0.38615" velocity="0.1"/>
  </joint>
  <joint name="shoulder_pan_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0.119525 0 0.34858"/>
    <parent link="torso_lift_link"/>
    <child link="shoulder_pan_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="33.82" lower="-1.6056" upper="1.6056" velocity="1.256"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0.117 0 0.0599999999999999"/>
    <parent link="shoulder_pan_link"/>
    <child link="shoulder_lift_link"/>
    <axis xyz="0 1 0"/>
    <limit effort="131.76" lower="-1.221" upper="1.518" velocity="1.454"/>
  </joint>
  <joint name="upperarm_roll_joint" type="continuous">
    <origin rpy="0 0 0" xyz="0.219 0 0"/>
    <parent link="shoulder_lift_link"/>
    <child link="upperarm_roll_link"/>
    <axis xyz="1 0 0"/>
    <limit effort="76.94" velocity="1.571"/>
  </joint>
  <joint name="elbow_flex_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0.133 0 0"/>
    <parent link="upperarm_roll_link"/>
    <child link="elbow_flex_link"/>
    <axis xyz="0 1 0"/>
    <limit effort="66.18" lower="-2.251" upper="2.251" velocity="1.521"/>
  </joint>
  <joint name="forearm_roll_joint" type="continuous">
    <origin rpy="0 0 0" xyz="0.197 0 0"/>
    <parent link="elbow_flex_link"/>
    <child link="forearm_roll_link"/>
    <axis xyz="1 0 0"/>
    <limit effort="29.35" velocity="1.571"/>
  </joint>
  <joint name="wrist_flex_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0.1245 0 0"/>
    <parent link="forearm_roll_link"/>
    <child link="wrist_flex_link"/>
    <axis xyz="0 1 0"/>
    <limit effort="25.7" lower="-2.16" upper="2.16" velocity="2.268"/>
  </joint>
  <joint name="wrist_roll_joint" type="continuous">
    <origin rpy="0 0 0" xyz="0.1385 0 0"/>
    <parent link="wrist_flex_link"/>
    <child link="wrist_roll_link"/>
    <axis xyz="1 0 0"/>
    <limit effort="7.36" velocity="2.268"/>
  </joint>
  <joint name="gripper_axis" type="fixed">
    <origin rpy="0 0 0" xyz="0.16645 0 0"/>
    <parent link="wrist_roll_link"/>
    <child link="gripper_link"/>
  </joint>
</robot>
