<!--
  wam.xml: a 7-DOF arm after the Barrett WAM (the paper's robot class), to carry the hand of
  hand.xml at its wrist (env.arm=wam): envs/hand.py:load_model attaches this arm's "base" at a
  scene's base frame with the name prefix "wam_" (bodies wam_base, wam_link1 .. wam_link7,
  joints wam_j1 .. wam_j7, geoms wam_forearm_col, wam_wrist_col, sites wam_flange, wam_palm)
  and the hand at the site wam_palm. Loads on its own for inspection.

  Kinematics: the WAM's Denavit-Hartenberg table (Barrett WAM User's Guide, AE-00, the
  7-DOF "kinematics" chapter; the same constants are in libbarrett and in the WAM models of
  jhu-lcsr/barrett_model), here written as the zero posture (arm straight up) in body frames
  parallel to the base frame:
    base -> J1 / J2 / J3 axes (the shoulder, all three intersect):  0.346 m up (ZSFE = 0.346)
    J1 about +z, J2 about +y, J3 about +z (along the upper arm)
    shoulder -> elbow (J4, about +y):  0.55 m up the upper arm and 0.045 m forward (+x)
                                      (DH d3 = 0.55, a3 = 0.045)
    elbow -> wrist centre (J5 about +z, J6 about +y, J7 about +z intersect):  back by
                                      0.045 m (a4 = -0.045) and 0.30 m up the forearm (d5)
    wrist centre -> tool flange: 0.06 m along J7 (d7 = 0.06)
    flange -> palm face centre (the "hand" body's origin): 0.06 m, the depth of hand.xml's
    palm (its palm box spans z = -0.06 .. 0), so the palm face is 0.12 m beyond the wrist
    centre along the approach axis (hand +z = J7 axis).
  Joint ranges (rad; User's Guide AE-00, joint range table): J1 +-2.6, J2 +-2.0, J3 +-2.8,
  J4 -0.9 .. 3.1, J5 -4.76 .. 1.24, J6 -1.6 .. 1.6, J7 +-3.0; MuJoCo limit constraints
  (limited by range, autolimits), so no command takes a joint outside them; their time
  constant is 0.01 s (solreflimit, the shortest MuJoCo advises at the scenes' 5 ms step; the
  default 0.02 s lets a joint pressed by its full torque 5 cm past its limit).
  Reach: shoulder -> wrist centre at most |(0.045, 0.55)| + |(0.045, 0.30)| = 0.5518 +
  0.3034 = 0.855 m; shoulder -> palm face at most 0.855 + 0.12 = 0.975 m.
  Masses (kg): the WAM Inertial Specifications (Barrett, AC-02; the same numbers are
  libbarrett's wam7 configuration): link 1 10.77, link 2 3.87, link 3 1.80, link 4 (elbow and
  forearm) 2.40, link 5 0.124, link 6 0.418, link 7 0.069. Centres of mass and diagonal
  inertias: rounded to the same document's order of magnitude (placed on each link's axis;
  the off-diagonal terms dropped); the arm is gravity compensated (gravcomp="1", as the WAM's
  controller does), so they shape only its inertia.
  Joint damping and armature (reflected rotor inertia of the WAM's cable drives): assumed
  values of a plausible order (damping 1.0 / 0.5 / 0.1 N m s/rad for the shoulder / elbow and
  upper-arm roll / wrist, armature 0.05 / 0.02 / 0.005 kg m^2), not measured ones.
  Joint torque limits (N m; the custom numeric "torque_limit", read by envs/hand.py):
  40, 40, 20, 20, 5, 5, 2, assumed of the order of the torques the WAM's motors deliver through
  their cable drives (its end effector's rated payload is about 4 kg, i.e. ~40 N at ~1 m).
  Collision: only the forearm (forearm_col) and the wrist (wrist_col) capsules collide,
  with hand.xml's bits (contype 2, conaffinity 0): they hit the scene's static geoms and
  objects, never each other, the other links or the hand; the base, shoulder and upper arm
  are visual only (they stay outside the cupboard and above the table).
-->
<mujoco model="wam">
  <compiler angle="radian" autolimits="true"/>

  <custom>
    <numeric name="torque_limit" data="40 40 20 20 5 5 2"/>
  </custom>

  <default>
    <default class="wam">
      <joint type="hinge" damping="0.1" armature="0.005" solreflimit="0.01 1"/>
      <default class="wam_col">
        <geom type="capsule" contype="2" conaffinity="0" condim="3" friction="1.0 0.005 0.0001"
              density="0" group="3" rgba="0.8 0.3 0.3 0.4"/>
      </default>
      <default class="wam_vis">
        <geom type="capsule" contype="0" conaffinity="0" density="0" group="1" rgba="0.8 0.8 0.82 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="wam">
      <geom name="base_vis" class="wam_vis" type="cylinder" size="0.1 0.05" pos="0 0 0.05"/>
      <body name="link1" pos="0 0 0.346" gravcomp="1">
        <joint name="j1" axis="0 0 1" range="-2.6 2.6" damping="1.0" armature="0.05"/>
        <inertial pos="0 0 -0.12" mass="10.77" diaginertia="0.13 0.11 0.09"/>
        <geom name="link1_vis" class="wam_vis" type="cylinder" size="0.09 0.12" pos="0 0 -0.14"/>
        <body name="link2" gravcomp="1">
          <joint name="j2" axis="0 1 0" range="-2.0 2.0" damping="1.0" armature="0.05"/>
          <inertial pos="0 0 0" mass="3.87" diaginertia="0.021 0.018 0.013"/>
          <geom name="link2_vis" class="wam_vis" size="0.07" fromto="0 -0.08 0 0 0.08 0"/>
          <body name="link3" gravcomp="1">
            <joint name="j3" axis="0 0 1" range="-2.8 2.8" damping="0.5" armature="0.02"/>
            <inertial pos="0.006 0 0.33" mass="1.80" diaginertia="0.06 0.06 0.002"/>
            <geom name="upper_arm_vis" class="wam_vis" size="0.045" fromto="0 0 0.05 0.045 0 0.5"/>
            <body name="link4" pos="0.045 0 0.55" gravcomp="1">
              <joint name="j4" axis="0 1 0" range="-0.9 3.1" damping="0.5" armature="0.02"/>
              <inertial pos="-0.035 0 0.14" mass="2.40" diaginertia="0.015 0.015 0.002"/>
              <geom name="elbow_vis" class="wam_vis" size="0.05" fromto="0 -0.05 0 0 0.05 0"/>
              <geom name="forearm_col" class="wam_col" size="0.04" fromto="-0.045 0 0.06 -0.045 0 0.25"/>
              <body name="link5" pos="-0.045 0 0.30" gravcomp="1">
                <joint name="j5" axis="0 0 1" range="-4.76 1.24" damping="0.1" armature="0.005"/>
                <inertial pos="0 0 0" mass="0.124" diaginertia="1e-4 1e-4 1e-4"/>
                <body name="link6" gravcomp="1">
                  <joint name="j6" axis="0 1 0" range="-1.6 1.6" damping="0.1" armature="0.005"/>
                  <inertial pos="0 0 0.01" mass="0.418" diaginertia="5e-4 5e-4 4e-4"/>
                  <geom name="wrist_col" class="wam_col" size="0.035" fromto="0 -0.03 0 0 0.03 0"/>
                  <body name="link7" gravcomp="1">
                    <joint name="j7" axis="0 0 1" range="-3.0 3.0" damping="0.1" armature="0.005"/>
                    <inertial pos="0 0 0.04" mass="0.069" diaginertia="4e-5 4e-5 4e-5"/>
                    <geom name="flange_vis" class="wam_vis" type="cylinder" size="0.04 0.03"
                          pos="0 0 0.03"/>
                    <site name="flange" pos="0 0 0.06" size="0.005"/>
                    <site name="palm" pos="0 0 0.12" size="0.005"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
