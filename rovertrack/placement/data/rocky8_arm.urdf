<?xml version="1.0"?>
<!--
  A 5-DOF instrument arm like Rocky 8's and MER's Instrument Deployment Device (IDD):
  azimuth, shoulder elevation, elbow, wrist pitch and turret roll, with a tool frame at the
  instrument's contact point. Frames follow rovertrack's rover frame at zero joint angles
  (x forward, y right, z down); the root link `arm_base` is mounted on the rover's `arm_base`
  frame. Positive elevation/elbow/wrist angles (about +y) raise the next link (x towards -z).
  The tool frame's +z axis is the approach direction (the instrument presses along +z);
  at zero it points straight down, 0.10 m below the turret axis.
  Link lengths: shoulder offset 0.05 m, upper arm 0.40 m, forearm 0.40 m, wrist 0.08 m.
  Masses and inertias are nominal (kinematics only).
-->
<robot name="rocky8_arm">
  <link name="arm_base"/>
  <link name="azimuth_link">
    <inertial><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="upper_arm">
    <inertial><origin xyz="0.2 0 0"/><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="forearm">
    <inertial><origin xyz="0.2 0 0"/><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="wrist">
    <inertial><mass value="0.5"/><inertia ixx="0.005" iyy="0.005" izz="0.005" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="turret">
    <inertial><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="tool"/>

  <joint name="azimuth" type="revolute">
    <parent link="arm_base"/><child link="azimuth_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.5708" upper="1.5708" effort="50" velocity="0.2"/>
  </joint>
  <joint name="elevation" type="revolute">
    <parent link="azimuth_link"/><child link="upper_arm"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.5708" upper="1.0472" effort="50" velocity="0.2"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0.40 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.7925" upper="2.7925" effort="50" velocity="0.2"/>
  </joint>
  <joint name="wrist_pitch" type="revolute">
    <parent link="forearm"/><child link="wrist"/>
    <origin xyz="0.40 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.7925" upper="2.7925" effort="20" velocity="0.3"/>
  </joint>
  <joint name="turret" type="revolute">
    <parent link="wrist"/><child link="turret"/>
    <origin xyz="0.08 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.5708" upper="1.5708" effort="20" velocity="0.3"/>
  </joint>
  <joint name="tool_contact" type="fixed">
    <parent link="turret"/><child link="tool"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
  </joint>
</robot>
