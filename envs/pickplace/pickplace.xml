<!--
  pickplace.xml: pick-and-place between cupboard shelves (paper Sec. V, Fig. 3).

  World frame: z up; the cupboard opens towards -y (the robot side); its shelf boards span
  x in [-0.4, 0.4] and y in [0, 0.4] (front edge at y = 0), 2 cm thick, tops at
  z = 0.30, 0.80, 1.30, 1.80 (shelf1 .. shelf4; the upper three are within reach).
  The tube (30 cm tall, 4 cm radius, 0.2 kg) stands on the centre shelf (shelf3) at
  (0, 0.12). The hand of ../assets/hand.xml points at the shelves (palm normal +y, fingers
  closing horizontally: thumb at -x, fingers 1 / 2 at +x, 2.5 cm above / below the palm centre).

  Collision geometry, chosen for MJX 3.17 (no cylinder-box collider there):
    tube       a convex 12-sided prism mesh (flats 4 cm from the axis): mesh-box through
               convex_convex, hand capsule-mesh through capsule_convex;
    shelves    boxes; only shelf2..shelf4 collide (shelf1 and the cupboard walls are visual);
    hand       capsules (hand.xml).
  Collision bits (hand.xml's convention): tube contype 1 / conaffinity 3, shelves 1 / 2,
  hand 2 / 0, floor 0 / 1, so the pairs are tube-hand (7 capsules x 2 contacts), tube-shelf
  (3 boards x 4 contacts), tube-floor (a tube dropped beside the shelves or knocked off them
  lands there instead of falling on, which the blow-up test took for exploding physics) and
  hand-shelf (7 capsules x 3 boards x 2 contacts; envs/pickplace/env.py turns off the board
  that is neither source nor target).
  Cameras: "closeup" (the source and the target shelf from the robot's side, 1.4 m from the
  tube: pi2jax.render's default), "overview" (from the robot's side, left and above) and
  "side" (from +x). Colours and cameras change no physics: palm light grey, fingers orange
  (hand.xml), tube blue, shelves wood; contact points and forces are drawn by pi2jax.render.
  Physics: 5 ms timestep (2 substeps per 10 ms DMP step), implicitfast, Newton with few
  iterations, pyramidal cones (as envs/grasp).
-->
<mujoco model="pickplace">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" solver="Newton" iterations="4"
          ls_iterations="8" cone="pyramidal">
    <flag eulerdamp="disable"/>
  </option>
  <size memory="2M"/>
  <visual>
    <global offwidth="640" offheight="480" azimuth="-150" elevation="-10"/>
    <scale contactwidth="0.15" contactheight="0.05" forcewidth="0.04"/>
    <map force="0.005"/>
  </visual>

  <include file="../assets/hand.xml"/>

  <asset>
    <mesh name="tube" vertex="0.04000 0.01072 -0.15000 0.02928 0.02928 -0.15000 0.01072 0.04000 -0.15000
      -0.01072 0.04000 -0.15000 -0.02928 0.02928 -0.15000 -0.04000 0.01072 -0.15000
      -0.04000 -0.01072 -0.15000 -0.02928 -0.02928 -0.15000 -0.01072 -0.04000 -0.15000
      0.01072 -0.04000 -0.15000 0.02928 -0.02928 -0.15000 0.04000 -0.01072 -0.15000
      0.04000 0.01072 0.15000 0.02928 0.02928 0.15000 0.01072 0.04000 0.15000
      -0.01072 0.04000 0.15000 -0.02928 0.02928 0.15000 -0.04000 0.01072 0.15000
      -0.04000 -0.01072 0.15000 -0.02928 -0.02928 0.15000 -0.01072 -0.04000 0.15000
      0.01072 -0.04000 0.15000 0.02928 -0.02928 0.15000 0.04000 -0.01072 0.15000"/>
  </asset>

  <default>
    <default class="shelf">
      <geom type="box" size="0.4 0.2 0.01" contype="1" conaffinity="2" condim="3"
            friction="0.6 0.005 0.0001" rgba="0.72 0.58 0.42 1"/>
    </default>
    <default class="cupboard_vis">
      <geom type="box" contype="0" conaffinity="0" rgba="0.72 0.58 0.42 0.25"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 -1.5 3" dir="0 0.5 -1" directional="true"/>
    <camera name="closeup" pos="-0.70 -1.10 1.85" xyaxes="0.864 -0.504 0.000 0.123 0.211 0.970"/>
    <camera name="overview" pos="-1.2 -1.6 2.2" xyaxes="0.8 -0.6 0 0.22 0.3 0.93"/>
    <camera name="side" pos="2.2 0.0 1.4" xyaxes="0 1 0 0 0 1"/>
    <geom name="floor" type="plane" size="2 2 0.05" pos="0 0 0" contype="0" conaffinity="1"
          rgba="0.5 0.5 0.5 1"/>
    <geom name="shelf1" class="shelf" pos="0 0.2 0.29" contype="0" conaffinity="0"/>
    <geom name="shelf2" class="shelf" pos="0 0.2 0.79"/>
    <geom name="shelf3" class="shelf" pos="0 0.2 1.29"/>
    <geom name="shelf4" class="shelf" pos="0 0.2 1.79"/>
    <geom name="back_wall" class="cupboard_vis" size="0.4 0.01 1.0" pos="0 0.41 1.0"/>
    <geom name="side_left" class="cupboard_vis" size="0.01 0.2 1.0" pos="-0.41 0.2 1.0"/>
    <geom name="side_right" class="cupboard_vis" size="0.01 0.2 1.0" pos="0.41 0.2 1.0"/>

    <body name="tube" pos="0 0.12 1.45">
      <freejoint name="tube_free"/>
      <geom name="tube" type="mesh" mesh="tube" mass="0.2" contype="1" conaffinity="3"
            condim="3" friction="1.0 0.005 0.0001" rgba="0.3 0.6 0.9 0.9"/>
      <site name="tube_bottom" pos="0 0 -0.15" size="0.005"/>
    </body>
  </worldbody>
</mujoco>
