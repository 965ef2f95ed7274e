<?xml version="1.0"?>
<!--
  Fujitsu HOAP-3 humanoid, RIGHT arm, 4 DOF, kinematics only, written for dsmp.

  What this model is
  ==================
  * The four arm joints used by Gribovskaya & Billard: shoulder pitch (flexion/extension),
    shoulder roll (abduction/adduction), upper-arm yaw (humeral rotation about the upper
    arm's long axis) and elbow pitch.  The three shoulder axes intersect at the shoulder
    centre.  The HOAP-3's 1-DOF hand (clench open/close, "wrist" joint R_WR of some models)
    is not modelled: it does not move the clench centre.
  * No meshes, no collision geometry.  Inertials are simple placeholders built from the
    approximate link masses of the CAD table in [SL] (0.21, 0.234, 0.1965, 0.216 kg) with
    thin-rod / small-sphere inertia, so that any URDF loader accepts the file; they are not
    identified dynamics.  Effort limits are placeholders (not modelled).

  Frames and conventions
  ======================
  * Root link "hoap3_r_shoulder_base": fixed to the chest, origin at the centre of the right
    shoulder, x forward, y left, z up (dsmp's hoap3_grasp world frame).  The shoulder sits
    0.111 m to the right of the chest centre line [TEO][FIE] (not part of this model).
  * Zero configuration: the arm hanging straight down (-z), elbow straight: hand at
    (0, 0, -0.282).
    - shoulder pitch, axis -y: positive raises the arm forward (flexion);
    - shoulder roll, axis +x: negative raises the right arm sideways, away from the body
      (abduction, towards -y); mirrored on the left arm, where abduction is positive;
    - upper-arm yaw, axis +z of the upper arm (along it, towards the shoulder);
    - elbow pitch, axis +y: negative bends the forearm forward (flexion).
    These signs are those that make the published ranges physical (151 deg of forward
    flexion, 96 deg of abduction, 115 deg of elbow flexion, no hyper-extension).
  * "hoap3_hand": the centre of the hand's clench, 0.171 m from the elbow along the forearm
    [TEO][FIE].  Axes: x along the forearm from the elbow towards the hand, y = the elbow
    axis, z = x cross y.  At the zero configuration x = -z, y = +y, z = +x of the base;
    with the elbow bent 90 deg (forearm pointing forward) the hand frame is parallel to the
    base frame.

  Sources of the numbers
  ======================
  [TEO]  roboticslab-uc3m/TEOTraGen, hoap3_structure.m (HOAP-3 model of UC3M's
         RoboticsLab, after the HOAP-3 instruction manual): arm link lengths 111 mm
         (shoulder offset from the centre line), 111 mm (shoulder - elbow), 171 mm
         (elbow - hand); right-arm joint ranges shoulder pitch -91..151 deg, shoulder roll
         -96..1 deg, shoulder yaw -91..91 deg, elbow pitch -115..1 deg.
  [FIE]  miguelgfierro/hoap3_arm_kinematics (HOAP-3 arm IK, docs/HOAP-3_manual.pdf):
         ARM_LINK2 = 0.111 m, ARM_LINK3 = 0.171 m; the same joint ranges (of the pitch,
         yaw and elbow joints) in its null-space term.
  [EPFL] chili-epfl/hoap3_description, hoap3.urdf: 0.111 m shoulder - elbow; ranges
         R_SFE -90..140, R_SAA -90..0, R_SHR -90..90, R_EB -115..0 deg (slightly narrower);
         its velocity limits are dummies (100).
  [SL]   mmmatjaz/SL-hoap3, hoap3User/config/LinkParametersSim.cf: arm link masses.
  Joint ranges below: [TEO] (they include a 1 deg margin around the manual's stops).

  Velocity limits: NOT FOUND in any source available here.  0.75 * pi rad/s (135 deg/s) is
  an ASSUMED placeholder, the same for the four joints; replace it when the HOAP-3
  specification's maximum joint speeds are known.
-->
<robot name="hoap3_right_arm">

  <link name="hoap3_r_shoulder_base"/>

  <!-- shoulder pitch (R_SFE), -91..151 deg [TEO] -->
  <joint name="hoap3_r_shoulder_pitch" type="revolute">
    <parent link="hoap3_r_shoulder_base"/>
    <child link="hoap3_r_shoulder_pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.588250" upper="2.635447" velocity="2.356194" effort="1.0"/>
  </joint>

  <link name="hoap3_r_shoulder_pitch_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.21"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>

  <!-- shoulder roll (R_SAA), -96..1 deg [TEO]; negative = abduction of the right arm -->
  <joint name="hoap3_r_shoulder_roll" type="revolute">
    <parent link="hoap3_r_shoulder_pitch_link"/>
    <child link="hoap3_r_shoulder_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.675516" upper="0.017453" velocity="2.356194" effort="1.0"/>
  </joint>

  <link name="hoap3_r_shoulder_roll_link">
    <inertial>
      <origin xyz="0 0 -0.045" rpy="0 0 0"/>
      <mass value="0.234"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0001"/>
    </inertial>
  </link>

  <!-- upper-arm yaw (R_SHR), -91..91 deg [TEO]; axis along the upper arm -->
  <joint name="hoap3_r_upper_arm_yaw" type="revolute">
    <parent link="hoap3_r_shoulder_roll_link"/>
    <child link="hoap3_r_upper_arm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.588250" upper="1.588250" velocity="2.356194" effort="1.0"/>
  </joint>

  <!-- upper arm, shoulder - elbow 0.111 m [TEO][FIE][EPFL] -->
  <link name="hoap3_r_upper_arm_link">
    <inertial>
      <origin xyz="0 0 -0.055" rpy="0 0 0"/>
      <mass value="0.1965"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.00005"/>
    </inertial>
  </link>

  <!-- elbow pitch (R_EB), -115..1 deg [TEO]; negative = flexion -->
  <joint name="hoap3_r_elbow_pitch" type="revolute">
    <parent link="hoap3_r_upper_arm_link"/>
    <child link="hoap3_r_forearm_link"/>
    <origin xyz="0 0 -0.111" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.007129" upper="0.017453" velocity="2.356194" effort="1.0"/>
  </joint>

  <!-- forearm and hand, elbow - clench 0.171 m [TEO][FIE] -->
  <link name="hoap3_r_forearm_link">
    <inertial>
      <origin xyz="0 0 -0.066" rpy="0 0 0"/>
      <mass value="0.216"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0001"/>
    </inertial>
  </link>

  <!-- centre of the clench; rpy = R_y(90 deg): x along the forearm towards the hand -->
  <joint name="hoap3_hand_joint" type="fixed">
    <parent link="hoap3_r_forearm_link"/>
    <child link="hoap3_hand"/>
    <origin xyz="0 0 -0.171" rpy="0 1.5707963267949 0"/>
  </joint>

  <link name="hoap3_hand"/>

</robot>
