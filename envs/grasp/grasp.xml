<!--
  grasp.xml: grasping under uncertainty (paper Sec. IV). The hand of ../assets/hand.xml, a
  bottle (cylinder r = 0.05 m, h = 0.22 m, 0.4 kg) standing on a table (the plane z = 0).
  World frame: the hand approaches along +x; the perceived bottle position is (0, 0) on the table.
  Collisions (contype / conaffinity, see hand.xml): hand <-> bottle, bottle <-> table and
  hand <-> table (the table's conaffinity 2): 17 + 14 contact slots in MJX.
  Cameras: "closeup" (the grasp from the front left, 0.6 m from it: pi2jax.render's default),
  "overview" (from behind the hand's start, above) and "side" (from -y).
  Colours and cameras change no physics: palm light grey, fingers orange (hand.xml), bottle
  blue, table dark grey-green; contact points and forces are drawn by pi2jax.render.
  Physics: timestep 0.005 s (2 substeps per 0.01 s DMP step), implicitfast integrator, Newton
  solver with few iterations, pyramidal cones; Euler damping is irrelevant for implicitfast.
-->
<mujoco model="grasp">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" solver="Newton" iterations="4"
          ls_iterations="8" cone="pyramidal">
    <flag eulerdamp="disable"/>
  </option>
  <size memory="2M"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <scale contactwidth="0.15" contactheight="0.05" forcewidth="0.04"/>
    <map force="0.005"/>
  </visual>

  <include file="../assets/hand.xml"/>

  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1" directional="true"/>
    <camera name="closeup" pos="0.12 -0.58 0.36" xyaxes="0.950 0.311 -0.000 -0.084 0.255 0.963"/>
    <camera name="overview" pos="-0.9 -0.6 0.7" xyaxes="0.55 -0.83 0 0.35 0.23 0.91"/>
    <camera name="side" pos="-0.05 -1.0 0.2" xyaxes="1 0 0 0 0.1 1"/>
    <geom name="table" type="plane" size="1 1 0.05" contype="1" conaffinity="2"
          friction="0.4 0.005 0.0001" rgba="0.35 0.4 0.38 1"/>
    <body name="bottle" pos="0 0 0.11">
      <freejoint name="bottle_free"/>
      <geom name="bottle" type="cylinder" size="0.05 0.11" mass="0.4" contype="1" conaffinity="3"
            condim="3" friction="0.4 0.005 0.0001" rgba="0.3 0.6 0.9 0.8"/>
    </body>
  </worldbody>
</mujoco>
