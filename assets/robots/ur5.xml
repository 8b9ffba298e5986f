<!--
  UR5 (classic CB-series UR5, not the e-series) with a simple parallel-jaw gripper.
  Only primitive geoms (no mesh or texture files). Written for MuJoCo 3.17.
  Meant to be included from a scene:  <include file="../robots/ur5.xml"/>

  Units: SI, ANGLES IN RADIANS. <compiler angle="radian"/> below is the only compiler
  setting; it is what the scenes set anyway, and lets this file load on its own.

  Kinematics: standard UR5 DH parameters, T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i),
    d = 0.089159 0 0 0.10915 0.09465 0.0823,  a = 0 -0.425 -0.39225 0 0 0,
    alpha = pi/2 0 0 pi/2 -pi/2 0.
  Body i carries hinge q_i about its local z and is placed at pos = (a_{i-1} 0 d_{i-1}),
  quat = Rx(alpha_{i-1}) * Rz(ref_i) on its parent.
  JOINT ZERO CONVENTION = DH ZERO: qpos = DH angle exactly (q = 0: arm stretched out
  horizontally). Site ur5_flange = DH frame 6, composed with Rz(+pi/2) of ur5_base.
  Each joint's ref is the home angle, and the layout is drawn at home, so qpos0 (what
  mj_resetData gives) is the home pose, not q = 0 (at q = 0 the gripper is in the floor).

  Home, elbow up, gripper pointing straight down (qpos0 of the arm joints):
    q_home = 1.3257971 -1.6725413 1.8640504 -1.7623054 -1.5707963 -1.8157955
    ur5_tcp = (0.45, 0, 0.25) in the world, rotation matrix diag(1, -1, -1), quat (0 1 0 0):
    tcp z (approach) = world -z, tcp y (finger opening axis) = world -y, tcp x = world +x.

  Gripper: actuator ur5_gripper_act, a rate command: act in [0, 1] (0 = fully open, 10 cm
  between pads; 1 = closed) integrates ctrl in [-4, 4] per second, so a full close takes
  0.25 s. It servos the pad gap (tendon ur5_gripper_gap, m) toward 0.10 - 0.11 * act
  (1 cm past closed, so that thin handles are squeezed too) at 400 N/m, capped at 20 N:
  ~20 N on the 6.6 cm mug, ~11 N on the drawer's 1.8 cm bar (2 cm past closed kept the
  pivoting expert's closed fingers from pushing the peg up in 6% of its episodes).
  Pads are 4.4 cm wide (tcp x) and 4 cm tall. With 2.4 cm pads a close that caught the
  mug on a pad's edge squeezed it out sideways like a bar of soap (a mug thrown across
  the table in three steps); at 6 cm the pads caught the drawer handle's posts.
  The stroke was 8 cm until the quickstart's first RL runs: 7 mm of clearance each side of
  the mug left a 1 cm band of tool positions along the closing axis that took the mug.
  At 10 cm the band is 3.5 cm wide. 12 cm gives 5 cm, but the finger links then touch the
  drawer front in `opening` (its expert fell to 75%).
  Arm servos are force-limited (40 N m on the big joints, 28 N m on the wrists, the real
  UR5's wrist rating; 10 N m failed the pouring expert's tilt in 8% of its episodes), so
  a finger pressed on the mug's rim cannot push the mug through the table.
  Measurements: docs/design/ur5-arm.md.
-->
<mujoco model="ur5">
  <compiler angle="radian"/>

  <default>
    <default class="ur5">
      <joint type="hinge" axis="0 0 1" armature="0.1" damping="2" range="-6.2831853 6.2831853"/>
      <position ctrlrange="-6.2831853 6.2831853"/>
      <!-- arm links: collide with contype-1 geoms (scene, gripper) but not with each other -->
      <default class="ur5/collision">
        <geom type="cylinder" contype="2" conaffinity="1" group="0" rgba="0.72 0.78 0.86 1"/>
      </default>
      <!-- decoration only: no contacts -->
      <default class="ur5/visual">
        <geom type="cylinder" contype="0" conaffinity="0" group="2" rgba="0.45 0.52 0.62 1"/>
      </default>
      <!-- gripper: dark, collides with everything; pads: grippy, stiff contacts (low creep) -->
      <default class="ur5/gripper">
        <geom type="box" contype="1" conaffinity="1" group="0" rgba="0.12 0.12 0.14 1"/>
        <default class="ur5/finger">
          <joint type="slide" range="0 0.05" ref="0.05" armature="0.01" damping="1"/>
          <default class="ur5/pad">
            <geom friction="1.5 0.01 0.001" condim="4" priority="1" solref="0.004 1" solimp="0.998 0.998 0.001"
                  rgba="0.05 0.05 0.05 1"/>
          </default>
        </default>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="ur5_base" childclass="ur5" pos="0 0 0" quat="0.7071068 0 0 0.7071068">
      <inertial pos="0 0 0.025" mass="4" diaginertia="0.0044 0.0044 0.0072"/>
      <geom class="ur5/collision" fromto="0 0 0 0 0 0.05" size="0.075"/>
      <geom class="ur5/visual" fromto="0 0 0.05 0 0 0.056" size="0.066"/>

      <!-- link 1: shoulder column, rotates about the vertical base axis -->
      <body name="ur5_shoulder_link" quat="0.788211766 0 0 0.615404105" gravcomp="1">
        <joint name="ur5_shoulder_pan" ref="1.3257971"/>
        <inertial pos="0 0 0.07" mass="3.7" diaginertia="0.0103 0.0103 0.0067"/>
        <geom class="ur5/collision" fromto="0 0 0.056 0 0 0.149" size="0.06"/>

        <!-- link 2: upper arm; DH frame 1 (z = shoulder-lift axis, arm along -x) -->
        <body name="ur5_upper_arm_link" pos="0 0 0.089159" quat="0.473927864 0.473927864 0.524778410 -0.524778410" gravcomp="1">
          <joint name="ur5_shoulder_lift" ref="-1.6725413"/>
          <inertial pos="-0.2125 0 0.13585" mass="8.39" diaginertia="0.0151 0.2269 0.2269"/>
          <geom class="ur5/collision" fromto="0 0 0.06 0 0 0.19" size="0.06"/>
          <geom class="ur5/collision" type="capsule" fromto="-0.06 0 0.13585 -0.37 0 0.13585" size="0.05"/>
          <geom class="ur5/visual" fromto="0 0 0.19 0 0 0.196" size="0.05"/>

          <!-- link 3: forearm; DH frame 2 -->
          <body name="ur5_forearm_link" pos="-0.425 0 0" quat="0.596209317 0 0 0.802829030" gravcomp="1">
            <joint name="ur5_elbow" ref="1.8640504" range="-3.1415927 3.1415927"/>
            <inertial pos="-0.1961 0 0.01615" mass="2.33" diaginertia="0.0041 0.0494 0.0494"/>
            <geom class="ur5/collision" fromto="0 0 -0.03 0 0 0.19" size="0.055"/>
            <geom class="ur5/collision" type="capsule" fromto="-0.05 0 0.01615 -0.35 0 0.01615" size="0.04"/>
            <geom class="ur5/visual" fromto="0 0 0.19 0 0 0.196" size="0.045"/>

            <!-- link 4: wrist 1; DH frame 3 -->
            <body name="ur5_wrist_1_link" pos="-0.39225 0 0" quat="0.636262290 0 0 -0.771472811" gravcomp="1">
              <joint name="ur5_wrist_1" ref="-1.7623054"/>
              <inertial pos="0 0 0.09" mass="1.22" diaginertia="0.0022 0.0022 0.0021"/>
              <geom class="ur5/collision" fromto="0 0 -0.035 0 0 0.10915" size="0.045"/>

              <!-- link 5: wrist 2; DH frame 4 -->
              <body name="ur5_wrist_2_link" pos="0 0 0.10915" quat="0.500000007 0.500000007 0.499999993 -0.499999993" gravcomp="1">
                <joint name="ur5_wrist_2" ref="-1.5707963"/>
                <inertial pos="0 0 0.07" mass="1.22" diaginertia="0.0022 0.0022 0.0021"/>
                <geom class="ur5/collision" fromto="0 0 -0.045 0 0 0.09465" size="0.045"/>

                <!-- link 6: wrist 3; DH frame 5. Flange = DH frame 6 at z = d6 -->
                <body name="ur5_wrist_3_link" pos="0 0 0.09465" quat="0.435156431 -0.435156431 -0.557349873 -0.557349873" gravcomp="1">
                  <joint name="ur5_wrist_3" ref="-1.8157955"/>
                  <inertial pos="0 0 0.05" mass="0.19" diaginertia="0.00013 0.00013 0.00018"/>
                  <geom class="ur5/collision" fromto="0 0 -0.045 0 0 0.0723" size="0.045"/>
                  <geom class="ur5/visual" fromto="0 0 0.0723 0 0 0.0823" size="0.0375" rgba="0.3 0.3 0.33 1"/>
                  <site name="ur5_flange" pos="0 0 0.0823" size="0.005" group="4"/>

                  <!-- gripper, frame = flange frame: z = approach, y = finger opening axis -->
                  <body name="ur5_gripper" childclass="ur5/gripper" pos="0 0 0.0823" gravcomp="1">
                    <inertial pos="0 0 0.02" mass="0.5" diaginertia="0.00077 0.00017 0.00081"/>
                    <geom name="ur5_palm" pos="0 0 0.02" size="0.025 0.065 0.02"/>
                    <!-- tool centre point: between the pad centres, 0.105 m past the flange -->
                    <site name="ur5_tcp" pos="0 0 0.105" size="0.006" group="4" rgba="1 1 0 1"/>

                    <!-- fingers: qpos = distance of each pad face from the tcp (0 .. 0.05); drawn open -->
                    <body name="ur5_left_finger" childclass="ur5/finger" pos="0 0.05 0.04" gravcomp="1">
                      <joint name="ur5_left_finger_joint" axis="0 1 0"/>
                      <inertial pos="0 0.012 0.05" mass="0.05" diaginertia="3.5e-5 3.5e-5 4e-6"/>
                      <geom pos="0 0.014 0.045" size="0.01 0.006 0.045"/>
                      <geom name="ur5_left_pad_geom" class="ur5/pad" pos="0 0.004 0.065" size="0.022 0.004 0.02"/>
                      <site name="ur5_left_pad" pos="0 0 0.065" size="0.004" group="4"/>
                    </body>
                    <body name="ur5_right_finger" childclass="ur5/finger" pos="0 -0.05 0.04" gravcomp="1">
                      <joint name="ur5_right_finger_joint" axis="0 -1 0"/>
                      <inertial pos="0 -0.012 0.05" mass="0.05" diaginertia="3.5e-5 3.5e-5 4e-6"/>
                      <geom pos="0 -0.014 0.045" size="0.01 0.006 0.045"/>
                      <geom name="ur5_right_pad_geom" class="ur5/pad" pos="0 -0.004 0.065" size="0.022 0.004 0.02"/>
                      <site name="ur5_right_pad" pos="0 0 0.065" size="0.004" group="4"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="ur5_left_finger" body2="ur5_right_finger"/>
  </contact>

  <!-- pad gap = sum of both finger openings; one actuator pulls on it -->
  <tendon>
    <fixed name="ur5_gripper_gap">
      <joint joint="ur5_left_finger_joint" coef="1"/>
      <joint joint="ur5_right_finger_joint" coef="1"/>
    </fixed>
  </tendon>

  <!-- keep the two fingers symmetric -->
  <equality>
    <joint joint1="ur5_right_finger_joint" joint2="ur5_left_finger_joint" polycoef="0 1 0 0 0" solref="0.005 1"/>
  </equality>

  <!-- joint servos, ctrl = target angle (rad). kv ~ critical damping at home inertia;
       settles to < 1 mm at the tcp in ~0.1-0.3 s. Force-limited (see the header). -->
  <actuator>
    <position name="ur5_shoulder_pan_act" class="ur5" joint="ur5_shoulder_pan" kp="6000" kv="160" forcerange="-40 40"/>
    <position name="ur5_shoulder_lift_act" class="ur5" joint="ur5_shoulder_lift" kp="10000" kv="300" forcerange="-40 40"/>
    <position name="ur5_elbow_act" class="ur5" joint="ur5_elbow" kp="5000" kv="150" ctrlrange="-3.1415927 3.1415927" forcerange="-40 40"/>
    <position name="ur5_wrist_1_act" class="ur5" joint="ur5_wrist_1" kp="1000" kv="25" forcerange="-28 28"/>
    <position name="ur5_wrist_2_act" class="ur5" joint="ur5_wrist_2" kp="800" kv="20" forcerange="-28 28"/>
    <position name="ur5_wrist_3_act" class="ur5" joint="ur5_wrist_3" kp="600" kv="17" forcerange="-28 28"/>
    <!-- The gripper's command is a rate: act (0 = open, 1 = closed) integrates ctrl in
         [-4, 4] per second, so open-to-closed takes 0.25 s, as a real parallel gripper's
         stroke does, instead of a jump of the target within one physics step.
         force = 400 * (0.10 - 0.11 * act - gap) - 10 * d(gap)/dt, at most 20 N: an off-axis
         close pushes the mug toward the centre instead of launching it. -->
    <general name="ur5_gripper_act" tendon="ur5_gripper_gap" ctrlrange="-4 4"
             dyntype="integrator" actlimited="true" actrange="0 1"
             gainprm="-44" biastype="affine" biasprm="40 -400 -10" forcerange="-20 20"/>
  </actuator>
</mujoco>
