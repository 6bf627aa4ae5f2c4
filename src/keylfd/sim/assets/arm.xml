<!--
  keylfd arm: a 7-DOF arm with a two-finger parallel hand, built from primitive geoms.

  Kinematics follow the Franka Emika Panda ("FR3/Panda robot and interface specifications",
  Franka Control Interface documentation, https://frankaemika.github.io/docs/control_parameters.html,
  section "Denavit-Hartenberg parameters" and "Limits for Panda"):
    modified DH: d1 = 0.333, d3 = 0.316, a4 = 0.0825, a5 = -0.0825, d5 = 0.384, a7 = 0.088,
    flange d = 0.107 (all metres); hand mounted at -45 deg about the flange z-axis, TCP 0.1034 m
    beyond the flange.
    joint position limits (rad): q1, q3, q5, q7: +-2.8973; q2: -1.7628..1.7628;
    q4: -3.0718..-0.0698; q6: -0.0175..3.7525.
    joint velocity limits (rad/s): 2.175 (q1-q4), 2.61 (q5-q7); torque limits 87 / 12 N m.
    gripper: each finger 0..0.04 m (0.08 m stroke), continuous grasp force 70 N.
  The body chain below is the usual MJCF encoding of those DH parameters (each link frame is the
  DH frame of its joint, rotated by +-90 deg about x).

  Masses are approximate (rounded from the published dynamic identification of the Panda,
  Gaz et al., IEEE RA-L 2019); inertias are approximated as diagonal, derived from the rounded
  masses and link sizes.  They only matter for contacts and servo tuning: every arm body has
  gravity compensation (gravcomp="1"), as the paper's robot.

  Collision geoms are capsules / cylinders / boxes close to the real link envelopes; the fingers
  are boxes with rubber-like friction so that they can catch on edges and push lids.

  Tool frame (site "ee"): between the fingertip pads, 0.1034 m from the flange.  Its z-axis points
  out of the hand (approach direction), its y-axis is the direction the fingers close along, x
  completes the right-handed frame.
-->
<mujoco model="keylfd_arm">
  <compiler angle="radian" autolimits="true"/>
  <!-- A high impratio (stiffer friction) stops grasped objects from creeping out of the fingers. -->
  <option integrator="implicitfast" impratio="10"/>

  <default>
    <default class="arm">
      <joint armature="0.1" damping="1" axis="0 0 1" range="-2.8973 2.8973"/>
      <general dyntype="none" biastype="affine" ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
      <geom contype="1" conaffinity="1" condim="3" friction="0.8 0.02 0.001" rgba="0.92 0.92 0.93 1"/>
      <default class="dark">
        <geom rgba="0.25 0.25 0.25 1"/>
      </default>
      <default class="finger">
        <joint axis="0 1 0" type="slide" range="0 0.04" armature="0.05" damping="2"/>
        <geom type="box" condim="4" friction="1.5 0.05 0.002" solref="0.004 1" rgba="0.2 0.2 0.2 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="arm" gravcomp="1">
      <inertial mass="0.63" pos="-0.04 0 0.05" diaginertia="0.0032 0.0039 0.0043"/>
      <geom name="link0_base" type="cylinder" size="0.09 0.07" pos="-0.03 0 0.07"/>
      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <inertial mass="4.97" pos="0.004 0.002 -0.048" diaginertia="0.0298 0.0298 0.0091"/>
        <joint name="joint1"/>
        <geom name="link1_column" type="capsule" size="0.06" fromto="0 0 -0.19 0 0 -0.04"/>
        <geom name="link1_shoulder" type="cylinder" size="0.06 0.065" quat="1 1 0 0"/>
        <body name="link2" quat="1 -1 0 0" gravcomp="1">
          <inertial mass="0.65" pos="-0.003 -0.029 0.003" diaginertia="0.0080 0.0060 0.0080"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom name="link2_upper" type="capsule" size="0.06" fromto="0 -0.04 0 0 -0.19 0"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0" gravcomp="1">
            <inertial mass="3.23" pos="0.028 0.039 -0.067" diaginertia="0.0372 0.0362 0.0108"/>
            <joint name="joint3"/>
            <geom name="link3_upper" type="capsule" size="0.06" fromto="0 0 -0.13 0 0 -0.03"/>
            <geom name="link3_elbow" type="capsule" size="0.055" fromto="0.0 0 0 0.07 0 0"/>
            <geom name="link3_elbow_joint" type="cylinder" class="dark" size="0.055 0.06" pos="0.0825 0 0" quat="1 1 0 0"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0" gravcomp="1">
              <inertial mass="3.59" pos="-0.053 0.104 0.027" diaginertia="0.0259 0.0196 0.0283"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom name="link4_elbow" type="capsule" size="0.055" fromto="0 0.04 0 -0.08 0.09 0"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0" gravcomp="1">
                <inertial mass="1.23" pos="-0.012 0.041 -0.038" diaginertia="0.0355 0.0295 0.0086"/>
                <joint name="joint5"/>
                <geom name="link5_forearm" type="capsule" size="0.05" fromto="0 0 -0.27 0 0 -0.06"/>
                <geom name="link5_forearm_rib" type="capsule" size="0.035" fromto="0 0.06 -0.22 0 0.06 -0.12"/>
                <geom name="link5_wrist" type="cylinder" size="0.05 0.06" pos="0 0 0" class="dark"/>
                <body name="link6" quat="1 1 0 0" gravcomp="1">
                  <inertial mass="1.67" pos="0.06 -0.014 -0.011" diaginertia="0.0020 0.0044 0.0054"/>
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom name="link6_housing" type="cylinder" size="0.05 0.04" pos="0 0 -0.01"/>
                  <geom name="link6_arm" type="capsule" size="0.045" fromto="0.02 0 0 0.088 0 0"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0" gravcomp="1">
                    <inertial mass="0.74" pos="0.011 -0.004 0.062" diaginertia="0.0125 0.0100 0.0048"/>
                    <joint name="joint7"/>
                    <geom name="link7_wrist" type="cylinder" class="dark" size="0.045 0.045" pos="0 0 0.06"/>
                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834" gravcomp="1">
                      <inertial mass="0.73" pos="-0.01 0 0.03" diaginertia="0.0010 0.0025 0.0017"/>
                      <geom name="hand_flange" type="cylinder" size="0.04 0.008" pos="0 0 0.006"/>
                      <geom name="hand_body" type="box" size="0.03 0.1 0.022" pos="0 0 0.036"/>
                      <site name="ee" pos="0 0 0.1034" size="0.005" rgba="1 0 0 0.5" group="4"/>
                      <body name="left_finger" pos="0 0 0.0584" gravcomp="1">
                        <inertial mass="0.015" pos="0 0.008 0.027" diaginertia="2.4e-6 2.4e-6 7.5e-7"/>
                        <joint name="finger_joint1" class="finger"/>
                        <geom name="left_finger_root" class="finger" size="0.0105 0.009 0.012" pos="0 0.009 0.012"/>
                        <geom name="left_finger_pad" class="finger" size="0.0085 0.006 0.0215" pos="0 0.006 0.0325"/>
                      </body>
                      <body name="right_finger" pos="0 0 0.0584" quat="0 0 0 1" gravcomp="1">
                        <inertial mass="0.015" pos="0 0.008 0.027" diaginertia="2.4e-6 2.4e-6 7.5e-7"/>
                        <joint name="finger_joint2" class="finger"/>
                        <geom name="right_finger_root" class="finger" size="0.0105 0.009 0.012" pos="0 0.009 0.012"/>
                        <geom name="right_finger_pad" class="finger" size="0.0085 0.006 0.0215" pos="0 0.006 0.0325"/>
                      </body>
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
    <!-- The wrist housing and the hand flange touch by construction. -->
    <exclude body1="link0" body2="link1"/>
    <exclude body1="link7" body2="hand"/>
    <exclude body1="link6" body2="link7"/>
    <exclude body1="link5" body2="link7"/>
    <exclude body1="hand" body2="left_finger"/>
    <exclude body1="hand" body2="right_finger"/>
  </contact>

  <tendon>
    <!-- Length = mean finger opening: one actuator drives both fingers. -->
    <fixed name="finger_split">
      <joint joint="finger_joint1" coef="0.5"/>
      <joint joint="finger_joint2" coef="0.5"/>
    </fixed>
  </tendon>

  <equality>
    <joint name="finger_coupling" joint1="finger_joint1" joint2="finger_joint2" solimp="0.95 0.99 0.001" solref="0.005 1"/>
  </equality>

  <actuator>
    <general class="arm" name="actuator1" joint="joint1" gainprm="4500" biasprm="0 -4500 -450"/>
    <general class="arm" name="actuator2" joint="joint2" gainprm="4500" biasprm="0 -4500 -450" ctrlrange="-1.7628 1.7628"/>
    <general class="arm" name="actuator3" joint="joint3" gainprm="3500" biasprm="0 -3500 -350"/>
    <general class="arm" name="actuator4" joint="joint4" gainprm="3500" biasprm="0 -3500 -350" ctrlrange="-3.0718 -0.0698"/>
    <general class="arm" name="actuator5" joint="joint5" gainprm="2000" biasprm="0 -2000 -200" forcerange="-12 12"/>
    <general class="arm" name="actuator6" joint="joint6" gainprm="2000" biasprm="0 -2000 -200" forcerange="-12 12" ctrlrange="-0.0175 3.7525"/>
    <general class="arm" name="actuator7" joint="joint7" gainprm="2000" biasprm="0 -2000 -200" forcerange="-12 12"/>
    <!-- Position servo on the mean opening (m); 140 N on the tendon = 70 N per finger at most. -->
    <general class="arm" name="hand" tendon="finger_split" ctrlrange="0 0.04" forcerange="-140 140"
             gainprm="3000" biasprm="0 -3000 -60"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 -0.7854 0 -2.3562 0 1.5708 0.7854 0.04 0.04"
         ctrl="0 -0.7854 0 -2.3562 0 1.5708 0.7854 0.04"/>
  </keyframe>
</mujoco>
