<?xml version="1.0"?>
<!-- A 6-DOF arm with UR20-class kinematics (1.75 m reach, 20 kg payload: the palletizing
     cobot), written for this project from the vendor's published DH parameters
     (d1 0.2363, a2 -0.8620, a3 -0.7287, d4 0.2010, d5 0.1593, d6 0.1543 m;
     alpha = [pi/2, 0, 0, pi/2, -pi/2, 0]), plus the project's 0.45 m suction tool.

     Frames: as robot_models/arm/ur10e_suction.urdf: link_i sits on joint i with z along its
     axis; the origin of joint i+1 is the DH fixed part Tz(d_i) Tx(a_i) Rx(alpha_i) of link i,
     so flange = link_6 * Tz(d6) and the closed-form UR inverse kinematics applies to
     base_link -> flange with these parameters (tamp.motion.kinematics.UR20).

     Collision geometry: cylinders and capsules that envelope the housings and tubes
     (radii 0.06-0.12 m). The suction cup's collision cylinder stops 3 mm above tool_tip.

     Limits: positions +-2 pi (elbow +-pi, as this project limits the UR10e), the shoulder
     lift -200 to +20 deg (the upper arm at most 20 deg below horizontal, in front or behind:
     the palletizing cell's software limit: the IK branches with the shoulder pointing down
     past it, nearest in joint distance to some staging picks, put the upper arm into a
     fixture or the arm itself); speeds
     2.0944 rad/s (joints 1-2, 120 deg/s), 2.6180 (joint 3, 150 deg/s) and 3.6652 (joints 4-6,
     210 deg/s) from the UR20 data sheet; efforts from the vendor's ROS description. Joint
     accelerations are not published; this project uses 3.0 rad/s^2 (joints 1-2), 4.5 (joint 3)
     and 6.0 (joints 4-6), three quarters of its UR10e values for the heavier links
     (robot_models/arm/ur20_limits.yaml).
     Masses: the UR20's published link masses (16.343, 29.632, 7.879, 3.054, 3.126, 0.846 kg);
     inertias of solid cylinders of that size. -->
<robot name="ur20_suction">
  <link name="base_link">
    <inertial><origin xyz="0 0 0.06"/><mass value="6.0"/>
      <inertia ixx="0.0288" ixy="0" ixz="0" iyy="0.0288" iyz="0" izz="0.0432"/></inertial>
    <visual><origin xyz="0 0 0.06"/><geometry><cylinder radius="0.12" length="0.12"/></geometry>
      <material name="ur_grey"><color rgba="0.55 0.57 0.6 1"/></material></visual>
    <collision><origin xyz="0 0 0.06"/><geometry><cylinder radius="0.12" length="0.12"/></geometry></collision>
  </link>

  <link name="shoulder_link">
    <inertial><origin xyz="0 0 0.19"/><mass value="16.343"/>
      <inertia ixx="0.0775" ixy="0" ixz="0" iyy="0.0775" iyz="0" izz="0.1081"/></inertial>
    <visual><origin xyz="0 0 0.19"/><geometry><cylinder radius="0.115" length="0.15"/></geometry>
      <material name="ur_blue"><color rgba="0.35 0.55 0.8 1"/></material></visual>
    <collision><origin xyz="0 0 0.19"/><geometry><cylinder radius="0.115" length="0.15"/></geometry></collision>
  </link>

  <link name="upper_arm_link">
    <inertial><origin xyz="-0.431 0 0.23"/><mass value="29.632"/>
      <inertia ixx="0.0948" ixy="0" ixz="0" iyy="1.882" iyz="0" izz="1.882"/></inertial>
    <!-- shoulder housing around the joint-2 axis -->
    <visual><origin xyz="0 0 0.12"/><geometry><cylinder radius="0.115" length="0.40"/></geometry>
      <material name="ur_grey"/></visual>
    <collision><origin xyz="0 0 0.12"/><geometry><cylinder radius="0.115" length="0.40"/></geometry></collision>
    <!-- upper arm tube, offset 0.23 m along the joint axis -->
    <visual><origin xyz="-0.431 0 0.23" rpy="0 1.5707963267948966 0"/>
      <geometry><capsule radius="0.08" length="0.862"/></geometry><material name="ur_grey"/></visual>
    <collision><origin xyz="-0.431 0 0.23" rpy="0 1.5707963267948966 0"/>
      <geometry><capsule radius="0.08" length="0.862"/></geometry></collision>
  </link>

  <link name="forearm_link">
    <inertial><origin xyz="-0.36435 0 0.05"/><mass value="7.879"/>
      <inertia ixx="0.0166" ixy="0" ixz="0" iyy="0.357" iyz="0" izz="0.357"/></inertial>
    <!-- elbow housing -->
    <visual><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.09" length="0.30"/></geometry>
      <material name="ur_grey"/></visual>
    <collision><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.09" length="0.30"/></geometry></collision>
    <visual><origin xyz="-0.36435 0 0.05" rpy="0 1.5707963267948966 0"/>
      <geometry><capsule radius="0.065" length="0.7287"/></geometry><material name="ur_grey"/></visual>
    <collision><origin xyz="-0.36435 0 0.05" rpy="0 1.5707963267948966 0"/>
      <geometry><capsule radius="0.065" length="0.7287"/></geometry></collision>
  </link>

  <link name="wrist_1_link">
    <inertial><origin xyz="0 0 0.135"/><mass value="3.054"/>
      <inertia ixx="0.0220" ixy="0" ixz="0" iyy="0.0220" iyz="0" izz="0.0086"/></inertial>
    <visual><origin xyz="0 0 0.135"/><geometry><cylinder radius="0.075" length="0.27"/></geometry>
      <material name="ur_blue"/></visual>
    <collision><origin xyz="0 0 0.135"/><geometry><cylinder radius="0.075" length="0.27"/></geometry></collision>
  </link>

  <link name="wrist_2_link">
    <inertial><origin xyz="0 0 0.16"/><mass value="3.126"/>
      <inertia ixx="0.0081" ixy="0" ixz="0" iyy="0.0081" iyz="0" izz="0.0088"/></inertial>
    <visual><origin xyz="0 0 0.16"/><geometry><cylinder radius="0.075" length="0.15"/></geometry>
      <material name="ur_blue"/></visual>
    <collision><origin xyz="0 0 0.16"/><geometry><cylinder radius="0.075" length="0.15"/></geometry></collision>
  </link>

  <link name="wrist_3_link">
    <inertial><origin xyz="0 0 0.11"/><mass value="0.846"/>
      <inertia ixx="0.0010" ixy="0" ixz="0" iyy="0.0010" iyz="0" izz="0.0012"/></inertial>
    <visual><origin xyz="0 0 0.11"/><geometry><cylinder radius="0.055" length="0.08"/></geometry>
      <material name="ur_grey"/></visual>
    <collision><origin xyz="0 0 0.11"/><geometry><cylinder radius="0.055" length="0.08"/></geometry></collision>
  </link>

  <link name="flange"/>

  <!-- suction tool: mounting plate, 0.38 m shaft, cup; tool_tip 0.45 m below the flange -->
  <link name="suction_tool">
    <inertial><origin xyz="0 0 0.18"/><mass value="1.2"/>
      <inertia ixx="0.0162" ixy="0" ixz="0" iyy="0.0162" iyz="0" izz="0.0006"/></inertial>
    <visual><origin xyz="0 0 0.01"/><geometry><cylinder radius="0.06" length="0.02"/></geometry>
      <material name="tool_dark"><color rgba="0.2 0.2 0.22 1"/></material></visual>
    <collision><origin xyz="0 0 0.01"/><geometry><cylinder radius="0.06" length="0.02"/></geometry></collision>
    <visual><origin xyz="0 0 0.21"/><geometry><cylinder radius="0.025" length="0.38"/></geometry>
      <material name="tool_dark"/></visual>
    <collision><origin xyz="0 0 0.21"/><geometry><cylinder radius="0.025" length="0.38"/></geometry></collision>
    <visual><origin xyz="0 0 0.4235"/><geometry><cylinder radius="0.04" length="0.053"/></geometry>
      <material name="cup_orange"><color rgba="0.95 0.55 0.15 1"/></material></visual>
    <collision><origin xyz="0 0 0.4235"/><geometry><cylinder radius="0.04" length="0.047"/></geometry></collision>
  </link>
  <link name="tool_tip"/>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="738" velocity="2.0944"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0 0.2363" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.4907" upper="0.3491" effort="738" velocity="2.0944"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="-0.8620 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="433" velocity="2.6180"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="-0.7287 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="107" velocity="3.6652"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0 0.2010" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="107" velocity="3.6652"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.1593" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="107" velocity="3.6652"/>
  </joint>
  <joint name="flange_joint" type="fixed">
    <parent link="wrist_3_link"/><child link="flange"/><origin xyz="0 0 0.1543"/>
  </joint>
  <joint name="tool_mount" type="fixed">
    <parent link="flange"/><child link="suction_tool"/><origin xyz="0 0 0"/>
  </joint>
  <joint name="tool_tip_joint" type="fixed">
    <parent link="suction_tool"/><child link="tool_tip"/><origin xyz="0 0 0.45"/>
  </joint>
</robot>
