<!--
  A bias-spring linear actuator: one SMA bundle pulls a slide against a spring, the commonest SMA
  actuator. Units: SI. Every value and its source: README.md beside this file.

  The slide `stroke` moves along -x toward the wire's anchor (its axis is -x, so q > 0 when the
  wire contracts). The bias spring is the slide joint's own spring: force -k (q - q_ref) with
  k = 500 N/m and q_ref = -15.095 mm, i.e. a preload of k |q_ref| = 7.548 N at q = 0, which is the
  wire's pre-stress times its area (100 MPa x pi 0.31^2 / 4 mm^2): the actuator starts at rest.
-->
<mujoco model="bias_spring">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0"/>
    <site size="0.0008" rgba="1 0.5 0 1"/>
  </default>

  <worldbody>
    <light name="key" pos="0 -0.3 0.4" dir="0 0.6 -0.6" directional="true"/>
    <geom name="base" type="box" size="0.075 0.015 0.002" pos="-0.045 0 -0.008" rgba="0.75 0.78 0.82 1"/>
    <geom name="anchor_block" type="box" size="0.004 0.008 0.006" pos="-0.104 0 0" rgba="0.1 0.45 0.2 1"/>
    <site name="wire_anchor" pos="-0.100 0 0"/>
    <camera name="front" pos="-0.05 -0.3 0.08" xyaxes="1 0 0 0 0.3 1"/>
    <body name="slider" pos="0 0 0">
      <!-- 20 g slider: an assumption (a small 3D-printed carriage) -->
      <inertial pos="0 0 0" mass="0.02" diaginertia="2e-6 2e-6 2e-6"/>
      <joint name="stroke" type="slide" axis="-1 0 0" stiffness="500" springref="-0.015095352700498955" damping="2"/>
      <geom name="carriage" type="box" size="0.008 0.008 0.006" rgba="0.55 0.55 0.6 1"/>
      <site name="wire_end" pos="0 0 0"/>
    </body>
  </worldbody>

  <tendon>
    <!-- The SMA bundle: 100 mm from the anchor to the slider at q = 0 -->
    <spatial name="sma" width="0.0004" rgba="0.75 0.75 0.8 1">
      <site site="wire_anchor"/>
      <site site="wire_end"/>
    </spatial>
  </tendon>
</mujoco>
