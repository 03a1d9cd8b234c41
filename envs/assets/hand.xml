<!--
  hand.xml: a three-fingered, 4-DOF hand after the Barrett BH280 on a free joint; the arm that
  carries it is a bounded wrench applied to the "hand" body (envs/hand.py), not a body here.

  Use: `<include file="hand.xml"/>` at the TOP level of a scene's <mujoco> element (not inside a
  <worldbody>): this file brings its own <default>, <worldbody>, <equality> and <actuator>
  sections, which MuJoCo merges with the scene's. It also loads on its own (for inspection).

  Hand frame ("hand" body, origin at the centre of the palm face):
    +z  palm normal = approach direction; straight fingers point along +z.
    +y  from the thumb towards fingers 1 and 2 (the thumb sits at y = -0.045, fingers at +0.045).
    +x  finger 1 side (finger 1 at x = +0.025, finger 2 at x = -0.025).
  Sizes (m): palm 0.09 across (y) x 0.08 (x) x 0.06 deep; each finger: proximal link 0.070,
  distal link 0.055 + 0.010 tip radius (0.135 total). The distal link is rigid, bent 0.3 rad
  towards the palm axis (the BH280's coupled distal joint modelled rigidly).

  Names:
    bodies     hand (free), f1_base, f1_prox, f2_base, f2_prox,
               th_prox (thumb)
    joints     hand_free (free: 7 qpos / 6 dof), spread1, spread2 (spread2 == spread1 through
               the equality "spread_coupling"), f1_flex, f2_flex, th_flex.
               Flex angle 0 = finger straight along +z, > 0 closes towards the palm axis,
               < 0 opens (range -1.1 .. 2.0 rad; the BH280 cannot hyperextend,
               but its 50 mm knuckle offset gives it a similar aperture); spread 0 = fingers 1, 2 parallel and opposite
               the thumb, pi/2 = fingers 1, 2 face each other (range 0 .. 1.57 rad).
    geoms      collision (class "hand_col"): palm_col, f1_prox_col, f1_dist_col, f2_prox_col,
               f2_dist_col, th_prox_col, th_dist_col  (all capsules: MJX supports
               capsule-{plane, sphere, capsule, cylinder, box}); the rest are visual only.
               Colours (no physics): the capsules, which are the finger links, orange and
               drawn (group 1, like the visual geoms); palm box and knuckles light grey, so
               palm and fingers stand out from each other and from any scene's objects.
    sites      hand_site (palm centre), f1_tip, f2_tip, th_tip
    equality   spread_coupling (joint: spread2 = spread1)
    actuators  (position servos, ctrl in rad, this order = the hand's 4 DOF)
               spread (spread1), f1_flex, f2_flex, th_flex
  Collision bits (contype / conaffinity): hand geoms 2 / 0, so the hand never collides with
  itself. A scene gives movable objects contype 1, conaffinity 3 (they collide with the hand
  and with static geoms), static geoms contype 1, conaffinity 2 (so the hand hits them too;
  conaffinity 0 lets the hand pass through).
  Hand bodies use gravcomp=1 (the arm's gravity compensation), so the arm's bounded wrench
  only carries inertial and contact forces.
-->
<mujoco model="hand">
  <default>
    <default class="hand">
      <joint damping="0.1" armature="0.002"/>
      <position kp="5" forcerange="-1.5 1.5"/>
      <default class="hand_col">
        <geom type="capsule" contype="2" conaffinity="0" condim="3" friction="1.0 0.005 0.0001"
              density="0" group="1" rgba="0.95 0.5 0.1 1"/>
      </default>
      <default class="hand_vis">
        <geom contype="0" conaffinity="0" density="0" group="1" rgba="0.85 0.85 0.88 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="hand" childclass="hand" gravcomp="1">
      <freejoint name="hand_free"/>
      <inertial pos="0 0 -0.03" mass="0.8" diaginertia="0.0012 0.0012 0.0010"/>
      <site name="hand_site" type="sphere" size="0.004" rgba="1 1 0 1"/>
      <geom name="palm_vis" class="hand_vis" type="box" size="0.04 0.045 0.03" pos="0 0 -0.03"/>
      <geom name="palm_col" class="hand_col" size="0.013" fromto="0 -0.032 -0.013 0 0.032 -0.013"/>

      <body name="f1_base" pos="0.025 0.045 0" gravcomp="1">
        <joint name="spread1" type="hinge" axis="0 0 -1" range="0 1.57"/>
        <inertial pos="0 0 0" mass="0.02" diaginertia="2e-6 2e-6 2e-6"/>
        <geom name="f1_knuckle_vis" class="hand_vis" type="cylinder" size="0.013 0.012"
              euler="0 90 0"/>
        <body name="f1_prox" gravcomp="1">
          <joint name="f1_flex" type="hinge" axis="1 0 0" range="-1.1 2.0"/>
          <inertial pos="0 0 0.05" mass="0.13" diaginertia="1e-4 1e-4 1e-5"/>
          <geom name="f1_prox_col" class="hand_col" size="0.012" fromto="0 0 0 0 0 0.07"/>
          <geom name="f1_dist_col" class="hand_col" size="0.010"
                fromto="0 0 0.07 0 -0.01625 0.12254"/>
          <site name="f1_tip" pos="0 -0.01625 0.12254" size="0.004" rgba="0 0 1 1"/>
        </body>
      </body>

      <body name="f2_base" pos="-0.025 0.045 0" gravcomp="1">
        <joint name="spread2" type="hinge" axis="0 0 1" range="0 1.57"/>
        <inertial pos="0 0 0" mass="0.02" diaginertia="2e-6 2e-6 2e-6"/>
        <geom name="f2_knuckle_vis" class="hand_vis" type="cylinder" size="0.013 0.012"
              euler="0 90 0"/>
        <body name="f2_prox" gravcomp="1">
          <joint name="f2_flex" type="hinge" axis="1 0 0" range="-1.1 2.0"/>
          <inertial pos="0 0 0.05" mass="0.13" diaginertia="1e-4 1e-4 1e-5"/>
          <geom name="f2_prox_col" class="hand_col" size="0.012" fromto="0 0 0 0 0 0.07"/>
          <geom name="f2_dist_col" class="hand_col" size="0.010"
                fromto="0 0 0.07 0 -0.01625 0.12254"/>
          <site name="f2_tip" pos="0 -0.01625 0.12254" size="0.004" rgba="0 0 1 1"/>
        </body>
      </body>

      <body name="th_prox" pos="0 -0.045 0" gravcomp="1">
        <joint name="th_flex" type="hinge" axis="-1 0 0" range="-1.1 2.0"/>
        <inertial pos="0 0 0.05" mass="0.13" diaginertia="1e-4 1e-4 1e-5"/>
        <geom name="th_knuckle_vis" class="hand_vis" type="cylinder" size="0.013 0.012"
              euler="0 90 0"/>
        <geom name="th_prox_col" class="hand_col" size="0.012" fromto="0 0 0 0 0 0.07"/>
        <geom name="th_dist_col" class="hand_col" size="0.010"
              fromto="0 0 0.07 0 0.01625 0.12254"/>
        <site name="th_tip" pos="0 0.01625 0.12254" size="0.004" rgba="0 0 1 1"/>
      </body>
    </body>
  </worldbody>

  <equality>
    <joint name="spread_coupling" joint1="spread2" joint2="spread1" polycoef="0 1 0 0 0"/>
  </equality>

  <actuator>
    <position name="spread" class="hand" joint="spread1" ctrlrange="0 1.57"/>
    <position name="f1_flex" class="hand" joint="f1_flex" ctrlrange="-1.1 2.0"/>
    <position name="f2_flex" class="hand" joint="f2_flex" ctrlrange="-1.1 2.0"/>
    <!-- the thumb opposes two fingers: twice their gain and torque, so closing is balanced -->
    <position name="th_flex" class="hand" joint="th_flex" ctrlrange="-1.1 2.0" kp="10"
              forcerange="-3 3"/>
  </actuator>
</mujoco>
