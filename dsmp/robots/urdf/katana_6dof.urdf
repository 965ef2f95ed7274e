<?xml version="1.0"?>
<!--
  Neuronics KATANA as Gribovskaya & Billard treat it: a 6-DOF arm whose pose IK is "fully
  determined" (paper SV-A).  Kinematics only, written for dsmp.

  Relation to the real arm (katana_6m180.urdf, robot name "katana-6m180")
  ======================================================================
  Everything is the KATANA 6M180 model of katana_6m180.urdf (its header lists the sources:
  KNI segment lengths, the katana_description joint ranges and speeds), except the 6th DOF:
  * On the real 6M180 the 6th motor opens the gripper jaws and does not move the tool centre
    point, so the arm is kinematically 5-DOF and a full 6-D pose is reachable only on a 5-D
    subset.  The paper counts six DOF and relies on the pose IK being fully determined.
  * APPROXIMATION: here the 6th joint is a wrist yaw ("katana_wrist_yaw_joint") about the
    wrist link's z axis, placed where the M5 roll axis starts (0.1473 m from the M4 axis),
    so the wrist is pitch (M4) - yaw - roll (M5).  With the yaw at 0 the forward kinematics
    equal the 6M180's with any jaw angle, so the sample data (generated on the 6M180) is
    reachable by both.  Its range (+-100 deg) and speed (the KATANA motor speed, 2.2089 rad/s)
    are assumptions, not KATANA data.
  * The jaw joint is fixed (jaws at 0): it never moved the TCP.
  Joint order: M1 pan, M2 lift, M3 lift, M4 lift, wrist yaw, M5 roll.
-->
<robot name="katana_6dof_paper">

  <link name="katana_base_link">
    <!-- base column (approximate mass) -->
    <inertial>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <mass value="1.4"/>
      <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.0015"/>
    </inertial>
  </link>

  <!-- M1, base pan.  Encoder range -173.35..165.65 deg (339.0 deg) [UOS];
       nominal 346 deg [KNI].  Axis height 0.2015 m [UOS] (placement: mounting face). -->
  <joint name="katana_motor1_pan_joint" type="revolute">
    <parent link="katana_base_link"/>
    <child link="katana_motor1_pan_link"/>
    <origin xyz="0 0 0.2015" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.025528" upper="2.891097" velocity="2.208932" effort="1.0"/>
  </joint>

  <link name="katana_motor1_pan_link">
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="0.75"/>
      <inertia ixx="0.0017" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.0013"/>
    </inertial>
  </link>

  <!-- M2, shoulder lift; 0 = upper arm horizontal, positive = up.
       Encoder range -7.75..124.25 deg (132.0 deg) [UOS]; nominal -15.75..124.25 [KNI].
       The shoulder axis intersects the pan axis ([KNI] kinematics has no offset). -->
  <joint name="katana_motor2_lift_joint" type="revolute">
    <parent link="katana_motor1_pan_link"/>
    <child link="katana_motor2_lift_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.135228" upper="2.168572" velocity="1.190799" effort="1.0"/>
  </joint>

  <!-- upper arm, 0.190 m [KNI][UOS] -->
  <link name="katana_motor2_lift_link">
    <inertial>
      <origin xyz="0.095 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0043" iyz="0" izz="0.0046"/>
    </inertial>
  </link>

  <!-- M3, elbow; 0 = forearm in line with the upper arm, positive = lift.
       Encoder range -127.30..117.70 deg (245.0 deg) [UOS]; nominal 250 deg [KNI].
       Velocity: measured value of [UOS] (half of 180 counts/10 ms at 47488 counts/turn). -->
  <joint name="katana_motor3_lift_joint" type="revolute">
    <parent link="katana_motor2_lift_link"/>
    <child link="katana_motor3_lift_link"/>
    <origin xyz="0.190 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.221804" upper="2.054223" velocity="1.190799" effort="1.0"/>
  </joint>

  <!-- forearm, 0.139 m [KNI][UOS] -->
  <link name="katana_motor3_lift_link">
    <inertial>
      <origin xyz="0.06 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0012" ixy="0" ixz="0" iyy="0.0023" iyz="0" izz="0.0031"/>
    </inertial>
  </link>

  <!-- M4, wrist lift; 0 = in line with the forearm, positive = bend down.
       Encoder range -116.50..107.50 deg (224.0 deg) [UOS]; nominal 230 deg [KNI]. -->
  <joint name="katana_motor4_lift_joint" type="revolute">
    <parent link="katana_motor3_lift_link"/>
    <child link="katana_motor4_lift_link"/>
    <origin xyz="0.139 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.033309" upper="1.876133" velocity="2.208932" effort="1.0"/>
  </joint>

  <!-- wrist segment up to the M5 housing, 0.1473 m [KNI] -->
  <link name="katana_motor4_lift_link">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <mass value="0.7"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0015" iyz="0" izz="0.0019"/>
    </inertial>
  </link>

  <!-- M5, wrist roll (rotation of the gripper about its approach axis, -x of the wrist link).
       Encoder range -171.50..164.50 deg (336.0 deg) [UOS]; nominal 342 deg [KNI].
       Joint origin placed on the roll axis 0.1473 m from the M4 axis [KNI] (any point of
       the axis gives the same kinematics). -->
  <joint name="katana_wrist_yaw_joint" type="revolute">
    <parent link="katana_motor4_lift_link"/>
    <child link="katana_wrist_yaw_link"/>
    <origin xyz="0.1473 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.745329" upper="1.745329" velocity="2.208932" effort="1.0"/>
  </joint>

  <!-- the added yaw stage (no length: yaw and roll axes intersect) -->
  <link name="katana_wrist_yaw_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/>
    </inertial>
  </link>

  <joint name="katana_motor5_wrist_roll_joint" type="revolute">
    <parent link="katana_wrist_yaw_link"/>
    <child link="katana_motor5_wrist_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-2.993240" upper="2.870985" velocity="2.208932" effort="1.0"/>
  </joint>

  <!-- M5 housing, flange and gripper body -->
  <link name="katana_motor5_wrist_roll_link">
    <inertial>
      <origin xyz="0.03 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.00012" ixy="0" ixz="0" iyy="0.00013" iyz="0" izz="0.0001"/>
    </inertial>
  </link>

  <!-- M6, the gripper motor: fixed here (jaws at 0), see the header; the 6th DOF of this
       model is the wrist yaw.  Hinge 0.0713 m beyond the M5 joint origin (approximate). -->
  <joint name="katana_motor6_gripper_joint" type="fixed">
    <parent link="katana_motor5_wrist_roll_link"/>
    <child link="katana_gripper_finger_link"/>
    <origin xyz="0.0713 0 0" rpy="0 0 0"/>
  </joint>

  <link name="katana_gripper_finger_link">
    <inertial>
      <origin xyz="0.03 0 0" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00002" iyz="0" izz="0.00002"/>
    </inertial>
  </link>

  <!-- flange: 147.3 + 41.0 = 188.3 mm from the M4 axis [KNI] -->
  <joint name="katana_flange_joint" type="fixed">
    <parent link="katana_motor5_wrist_roll_link"/>
    <child link="katana_flange"/>
    <origin xyz="0.041 0 0" rpy="3.14159265358979 -1.5707963267949 0"/>
  </joint>

  <link name="katana_flange"/>

  <!-- tool centre point of the angle gripper: 147.3 + 155.5 = 302.8 mm from the M4 axis
       [KNI] (= 0.1523 + 0.1505 m of [UOS]).  rpy makes z the approach axis (+x of the link),
       x = +z of the link, y = -y of the link. -->
  <joint name="katana_tcp_joint" type="fixed">
    <parent link="katana_motor5_wrist_roll_link"/>
    <child link="katana_tcp"/>
    <origin xyz="0.1555 0 0" rpy="3.14159265358979 -1.5707963267949 0"/>
  </joint>

  <link name="katana_tcp"/>

</robot>
