<!--
  Franka Emika Panda with the Franka Hand, written from Franka's published modified-DH (Craig)
  parameters, joint limits and link masses (see README.md). Collision geometry is primitives only
  (capsules and boxes, geom group 3) so the model works in MJX; visual geoms (group 2) reuse the
  same shapes and never collide. Body frames are the DH frames: body i's origin is DH frame i and
  its joint turns about local z.
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="panda">
      <joint armature="0.1" damping="0"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0" rgba="0.92 0.92 0.92 1"/>
      </default>
      <default class="collision">
        <geom group="3" contype="1" conaffinity="1" density="0" rgba="0.9 0.3 0.3 0.4"/>
      </default>
      <default class="pad">
        <geom group="3" contype="1" conaffinity="1" density="0" condim="4" priority="1"
              friction="1.2 0.02 0.0001" solref="0.004 1" rgba="0.9 0.3 0.3 0.4"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <body name="link0" childclass="panda">
      <inertial pos="-0.04 0 0.06" mass="2.9" diaginertia="0.010 0.012 0.012"/>
      <geom name="link0_vis0" class="visual" type="box" size="0.11 0.09 0.05" pos="-0.04 0 0.05"/>
      <geom name="link0_vis1" class="visual" type="capsule" size="0.07" fromto="0 0 0.05 0 0 0.14"/>
      <geom name="link0_col0" class="collision" type="box" size="0.11 0.09 0.05" pos="-0.04 0 0.05"/>
      <geom name="link0_col1" class="collision" type="capsule" size="0.07" fromto="0 0 0.05 0 0 0.14"/>
      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <inertial pos="0 -0.004 -0.12" mass="4.97" diaginertia="0.070 0.070 0.010"/>
        <joint name="joint1" type="hinge" axis="0 0 1" range="-2.8973 2.8973" limited="true" armature="0.1"/>
        <geom name="link1_vis0" class="visual" type="capsule" size="0.06" fromto="0 0 -0.19 0 0 0"/>
        <geom name="link1_col0" class="collision" type="capsule" size="0.06" fromto="0 0 -0.19 0 0 0"/>
        <body name="link2" pos="0 0 0" quat="0.70710678118654757 -0.70710678118654757 0 0" gravcomp="1">
          <inertial pos="0 -0.07 0.0" mass="0.65" diaginertia="0.0040 0.0010 0.0040"/>
          <joint name="joint2" type="hinge" axis="0 0 1" range="-1.7628 1.7628" limited="true" armature="0.1"/>
          <geom name="link2_vis0" class="visual" type="capsule" size="0.06" fromto="0 0 -0.06 0 0 0.06"/>
          <geom name="link2_vis1" class="visual" type="capsule" size="0.06" fromto="0 0 0 0 -0.19 0"/>
          <geom name="link2_col0" class="collision" type="capsule" size="0.06" fromto="0 0 -0.06 0 0 0.06"/>
          <geom name="link2_col1" class="collision" type="capsule" size="0.06" fromto="0 0 0 0 -0.19 0"/>
          <body name="link3" pos="0 -0.316 0" quat="0.70710678118654757 0.70710678118654757 0 0" gravcomp="1">
            <inertial pos="0.03 0.01 -0.06" mass="3.23" diaginertia="0.025 0.025 0.008"/>
            <joint name="joint3" type="hinge" axis="0 0 1" range="-2.8973 2.8973" limited="true" armature="0.1"/>
            <geom name="link3_vis0" class="visual" type="capsule" size="0.06" fromto="0 0 -0.15 0 0 0"/>
            <geom name="link3_vis1" class="visual" type="capsule" size="0.06" fromto="0 0 0 0.0825 0 0"/>
            <geom name="link3_col0" class="collision" type="capsule" size="0.06" fromto="0 0 -0.15 0 0 0"/>
            <geom name="link3_col1" class="collision" type="capsule" size="0.06" fromto="0 0 0 0.0825 0 0"/>
            <body name="link4" pos="0.0825 0 0" quat="0.70710678118654757 0.70710678118654757 0 0" gravcomp="1">
              <inertial pos="-0.04 0.05 0.01" mass="3.59" diaginertia="0.025 0.015 0.025"/>
              <joint name="joint4" type="hinge" axis="0 0 1" range="-3.0718 -0.0698" limited="true" armature="0.1"/>
              <geom name="link4_vis0" class="visual" type="capsule" size="0.06" fromto="0 0 -0.055 0 0 0.055"/>
              <geom name="link4_vis1" class="visual" type="capsule" size="0.06" fromto="0 0 0 -0.0825 0.11 0"/>
              <geom name="link4_col0" class="collision" type="capsule" size="0.06" fromto="0 0 -0.055 0 0 0.055"/>
              <geom name="link4_col1" class="collision" type="capsule" size="0.06" fromto="0 0 0 -0.0825 0.11 0"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.70710678118654757 -0.70710678118654757 0 0" gravcomp="1">
                <inertial pos="0 0.02 -0.14" mass="1.23" diaginertia="0.030 0.028 0.004"/>
                <joint name="joint5" type="hinge" axis="0 0 1" range="-2.8973 2.8973" limited="true" armature="0.05"/>
                <geom name="link5_vis0" class="visual" type="capsule" size="0.06" fromto="0 0 -0.27 0 0 -0.16"/>
                <geom name="link5_vis1" class="visual" type="capsule" size="0.04" fromto="0 0 -0.16 0 0 -0.02"/>
                <geom name="link5_col0" class="collision" type="capsule" size="0.06" fromto="0 0 -0.27 0 0 -0.16"/>
                <geom name="link5_col1" class="collision" type="capsule" size="0.04" fromto="0 0 -0.16 0 0 -0.02"/>
                <body name="link6" pos="0 0 0" quat="0.70710678118654757 0.70710678118654757 0 0" gravcomp="1">
                  <inertial pos="0.05 -0.01 0.0" mass="1.67" diaginertia="0.0020 0.0040 0.0045"/>
                  <joint name="joint6" type="hinge" axis="0 0 1" range="-0.0175 3.7525" limited="true" armature="0.05"/>
                  <geom name="link6_vis0" class="visual" type="capsule" size="0.055" fromto="0 0 -0.05 0 0 0.02"/>
                  <geom name="link6_vis1" class="visual" type="capsule" size="0.05" fromto="0 0 0 0.088 0 0"/>
                  <geom name="link6_col0" class="collision" type="capsule" size="0.055" fromto="0 0 -0.05 0 0 0.02"/>
                  <geom name="link6_col1" class="collision" type="capsule" size="0.05" fromto="0 0 0 0.088 0 0"/>
                  <body name="link7" pos="0.088 0 0" quat="0.70710678118654757 0.70710678118654757 0 0" gravcomp="1">
                    <inertial pos="0 0 0.07" mass="0.74" diaginertia="0.0012 0.0012 0.0008"/>
                    <joint name="joint7" type="hinge" axis="0 0 1" range="-2.8973 2.8973" limited="true" armature="0.05"/>
                    <geom name="link7_vis0" class="visual" type="capsule" size="0.04" fromto="0 0 0.0 0 0 0.075"/>
                    <geom name="link7_col0" class="collision" type="capsule" size="0.04" fromto="0 0 0.0 0 0 0.075"/>
                    <site name="flange" pos="0 0 0.107" size="0.01" group="4"/>
                    <!-- The hand is mounted on the flange (d = 0.107) and turned -pi/4 about its z. -->
                    <body name="hand" pos="0 0 0.107" quat="0.92387953251128674 0 0 -0.38268343236508978" gravcomp="1">
                      <inertial pos="0 0 0.03" mass="0.73" diaginertia="0.0025 0.0003 0.0026"/>
                      <geom name="hand_vis0" class="visual" type="box" size="0.03 0.1 0.0325" pos="0 0 0.0325"/>
                      <geom name="hand_col0" class="collision" type="box" size="0.03 0.1 0.0325" pos="0 0 0.0325"/>
                      <!-- Grasp centre between the fingertips, hand orientation. -->
                      <site name="tcp" pos="0 0 0.1034" size="0.01" group="4" rgba="0 1 0 1"/>
                      <!-- Fingers slide along +y / -y of the hand; the inner pad face of each finger lies at
                           |y| = finger_joint, so the gap between the pads equals 2 * finger_joint. Pads run from
                           z = 0.0584 to z = 0.1134 in the hand frame (the tcp, z = 0.1034, is 10 mm above the tip). -->
                      <body name="left_finger" pos="0 0 0.0584" gravcomp="1">
                        <inertial pos="0 0.008 0.0275" mass="0.015" diaginertia="4e-6 2.3e-6 2.3e-6"/>
                        <joint name="finger_joint1" type="slide" axis="0 1 0" range="0 0.04" limited="true" armature="0.05" damping="2"/>
                        <geom name="left_finger_vis0" class="visual" type="box" size="0.01 0.008 0.0275" pos="0 0.008 0.0275"/>
                        <geom name="left_finger_col0" class="pad" type="box" size="0.01 0.008 0.0275" pos="0 0.008 0.0275"/>
                      </body>
                      <body name="right_finger" pos="0 0 0.0584" gravcomp="1">
                        <inertial pos="0 -0.008 0.0275" mass="0.015" diaginertia="4e-6 2.3e-6 2.3e-6"/>
                        <joint name="finger_joint2" type="slide" axis="0 -1 0" range="0 0.04" limited="true" armature="0.05" damping="2"/>
                        <geom name="right_finger_vis0" class="visual" type="box" size="0.01 0.008 0.0275" pos="0 -0.008 0.0275"/>
                        <geom name="right_finger_col0" class="pad" type="box" size="0.01 0.008 0.0275" pos="0 -0.008 0.0275"/>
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
    <!-- Links that share a joint: their primitives overlap around it in every configuration.
         Also pairs two links apart that cannot meet within the joint limits (link0-link2,
         link1-link3, link2-link4, link6-hand, link7-fingers: no contact in 5000 random
         configurations) and link5-link7, whose capsules overlap by a few mm only near the q6 upper
         limit, where the real links clear each other; hand-link5 stays checked. Excluding the
         pairs also keeps MJX from evaluating them. -->
    <exclude body1="link0" body2="link1"/>
    <exclude body1="link0" body2="link2"/>
    <exclude body1="link1" body2="link2"/>
    <exclude body1="link1" body2="link3"/>
    <exclude body1="link2" body2="link3"/>
    <exclude body1="link2" body2="link4"/>
    <exclude body1="link3" body2="link4"/>
    <exclude body1="link4" body2="link5"/>
    <exclude body1="link5" body2="link6"/>
    <exclude body1="link5" body2="link7"/>
    <exclude body1="link6" body2="link7"/>
    <exclude body1="link6" body2="hand"/>
    <exclude body1="link7" body2="hand"/>
    <exclude body1="hand" body2="left_finger"/>
    <exclude body1="hand" body2="right_finger"/>
    <exclude body1="left_finger" body2="right_finger"/>
    <exclude body1="link7" body2="left_finger"/>
    <exclude body1="link7" body2="right_finger"/>
  </contact>

  <equality>
    <joint name="finger_coupling" joint1="finger_joint1" joint2="finger_joint2" solref="0.004 1" solimp="0.95 0.99 0.001"/>
  </equality>

  <actuator>
    <position name="actuator1" joint="joint1" kp="10000" kv="160" ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
    <position name="actuator2" joint="joint2" kp="12000" kv="280" ctrlrange="-1.7628 1.7628" forcerange="-87 87"/>
    <position name="actuator3" joint="joint3" kp="8000" kv="110" ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
    <position name="actuator4" joint="joint4" kp="8000" kv="130" ctrlrange="-3.0718 -0.0698" forcerange="-87 87"/>
    <position name="actuator5" joint="joint5" kp="4000" kv="30" ctrlrange="-2.8973 2.8973" forcerange="-12 12"/>
    <position name="actuator6" joint="joint6" kp="3000" kv="26" ctrlrange="-0.0175 3.7525" forcerange="-12 12"/>
    <position name="actuator7" joint="joint7" kp="2000" kv="17" ctrlrange="-2.8973 2.8973" forcerange="-12 12"/>
    <!-- One actuator closes both fingers through the equality; ctrl = opening of each finger [m]. -->
    <position name="fingers" joint="finger_joint1" kp="1000" kv="40" ctrlrange="0 0.04" forcerange="-70 70"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 -0.785 0 -2.356 0 1.571 0.785 0.04 0.04"
         ctrl="0 -0.785 0 -2.356 0 1.571 0.785 0.04"/>
  </keyframe>
</mujoco>
