<?xml version="1.0"?>
<!--
  Neuronics KATANA 6M180 (the "300/400/450 - 6M180" arms), kinematics only, written for dsmp.

  What this model is
  ==================
  * Six joints, as the arm is counted in Gribovskaya & Billard ("6-DOF KATANA"): the KATANA
    6M has six motors.  M1..M5 move the arm:
        M1 base pan (vertical axis), M2 shoulder lift, M3 elbow lift, M4 wrist lift
        (M2..M4 are three parallel horizontal axes), M5 wrist roll = the rotation of the
        gripper about its own approach axis;
    M6 opens and closes the gripper jaws.
    ASSUMPTION about the 6th DOF: joint 6 ("katana_motor6_gripper_joint") is M6, the
    gripper's own rotary motor (the jaw angle).  It moves the finger link only, NOT the tool
    centre point: the column of the end-effector Jacobian for joint 6 is identically zero,
    so the arm is kinematically a 5-DOF arm (3 position + 2 orientation DOF: the approach
    axis can only tilt inside the vertical plane that contains the pan axis).  A full 6-D
    pose target is therefore tracked in a least-squares sense, not exactly.  Lock joint 6
    (pinocchio.buildReducedModel) to get the 5-DOF arm.
  * No meshes, no collision geometry.  Inertials are simple placeholders (approximate link
    masses, thin-rod / small-sphere inertia) so that any URDF loader accepts the file; they
    are not identified dynamics.  Effort limits are placeholders (not modelled).

  Frames and conventions
  ======================
  * Root link "katana_base_link": the mounting face of the base (bottom of the robot), z up,
    x = the horizontal direction the arm points at M1 = 0.  dsmp's katana_brick world frame
    is this frame (table surface = z 0).  Placement choice: this puts the M1 axis at x = y = 0
    and the M2 (shoulder) axis 0.2015 m above the mounting face.
  * Zero configuration: upper arm, forearm and wrist stretched horizontally along +x.
    Positive M2 and M3 lift (rotate about -y at M1 = 0), positive M4 bends the wrist down
    (about +y); M5 rotates about the approach axis (axis -x of the wrist link).  These are the
    signs and the zero offsets of the ROS katana_description model (see below), so joint
    values are interchangeable with it; KNI motor angles relate as q = q_KNI - pi for
    M1, M3, M4, M5 and q = q_KNI for M2.
  * "katana_flange": the flange of M5 (no tool), 0.1883 m from the M4 axis.
  * "katana_tcp": tool centre point of the standard KATANA angle gripper, 0.3028 m from the
    M4 axis along the approach axis.  Axes: z = approach (pointing out of the gripper),
    and at M5 = 0 the x axis lies in the plane of the arm; with M1 = 0 and the gripper
    pointing straight down the katana_tcp frame is R_x(180 deg) of the base frame, the
    "gripper down" orientation of dsmp's sample data.

  Sources of the numbers
  ======================
  [KNI]  Neuronics KATANA Native Interface 4.x, AnalyticalGuess kinematics6M180
         (Kinematics6M180::initialize, "data for Katana6M180 with flange"): segment lengths
         190.0 (M2->M3), 139.0 (M3->M4), 147.3 (M4->M5 flange base) and 41.0 mm (flange),
         "for anglegripper: 155.5" mm instead of 41.0; motor angle ranges
         M1 6.65..352.65 deg (346), M2 -15.75..124.25 (140), M3 52.7..302.7 (250),
         M4 63.5..293.5 (230), M5 8.5..350.5 (342); 51200 encoder counts per motor turn
         (M2: 94976, M3: 47488).
  [UOS]  uos/katana_driver, katana_description/urdf/katana_300_6m180.urdf.xacro ("all
         values from the katana manual"): base height 0.2015 m, link lengths 0.19, 0.139,
         0.1523 + 0.1505 (= 0.3028 = 147.3 + 155.5 mm of [KNI]); joint limits computed with
         the KNI's GetEncoderMinPos()/GetEncoderMaxPos() (the motor ENCODER ranges, a little
         narrower than the [KNI] angle ranges): M1 339.0 deg, M2 132.0, M3 245.0, M4 224.0,
         M5 336.0; maximum speed 180 encoder counts / 10 ms for every motor ("Katana 4D
         documentation") = 2.2089 rad/s (126.6 deg/s) at 51200 counts/turn, 1.1908 rad/s
         for M2 (94976 counts/turn); M3 measured at half of the formula's 2.3816 rad/s, so
         1.1908 rad/s; finger (gripper) range -0.44..0.30 rad, 0.7188 rad/s.
  The joint limits below are the [UOS] encoder ranges (the conservative choice); the wider
  nominal [KNI] angle ranges are given in each joint's comment.

  Workspace note
  ==============
  With the gripper pointing straight down the M4 axis is 0.3028 m above the TCP, so the TCP is
  at most 0.190 + 0.139 = 0.329 m from the pan axis (less where M4's stop binds): gripper-down
  poses exist only close to the base and low (about r <= 0.25 m at z = 0.05 m, r <= 0.20 m at
  z = 0.10 m).  Position alone is reachable in nearly all of r = 0.15-0.50 m, z = 0.05-0.30 m;
  at the sample data's 0.35-0.43 m the approach axis must tilt 15-55 deg outward from vertical.
-->
<robot name="katana_6m180">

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
  <joint name="katana_motor5_wrist_roll_joint" type="revolute">
    <parent link="katana_motor4_lift_link"/>
    <child link="katana_motor5_wrist_roll_link"/>
    <origin xyz="0.1473 0 0" rpy="0 0 0"/>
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

  <!-- M6, the gripper motor = the 6th DOF (see the header): jaw angle of the finger.
       Range and speed of the finger joint of [UOS]; hinge 0.0713 m beyond the M5 joint
       origin (0.2186 m from the M4 axis, from the [UOS] gripper geometry; approximate).
       It does not move katana_tcp or katana_flange. -->
  <joint name="katana_motor6_gripper_joint" type="revolute">
    <parent link="katana_motor5_wrist_roll_link"/>
    <child link="katana_gripper_finger_link"/>
    <origin xyz="0.0713 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.44" upper="0.30" velocity="0.718834" effort="1.0"/>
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
