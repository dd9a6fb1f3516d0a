<!--
  SMA-wire bionic joint with a differential pulley set
  (Zhu, Jia, Niu, Dong: Biomimetics 2024, 9, 210; Section 2, Fig. 2 and Fig. 4, Tables 1-2).

  Units: SI (m, kg, s). The numbers below are Table 1-2's geometry; smajoint_mj.model
  recomputes every radius-, length- and mass-dependent value from a parameter set when it
  loads this file, so the file and the parameter set cannot disagree (tests/test_model.py).

  Left side  = flexion  = movable pulley 1, force wires 1 and 2, PCBs 1 and 2 (y < 0).
  Right side = extension = movable pulley 2, force wires 3 and 4, PCBs 3 and 4 (y > 0).
  theta > 0 when the left SMA bundle contracts (Section 2: the left wires flex the joint).

  Force wire 1 (Section 2): knot in the large groove -> along the large groove -> under the
  V-groove bearing of movable pulley 1 -> along the small groove -> knot in the small groove.
  It is a spatial tendon held at constant length by an equality constraint; its two strands
  leave the pulley on opposite sides, so a rotation theta pays out r1*theta and takes in
  r2*theta: the loop lengthens by (r1 - r2) theta and the movable pulley drops (Eq. 11).
  Force wire 2 ties the movable pulley to PCB 1 (rigid here: it is always in tension).
  The SMA bundle (n wires, Table 2) runs from PCB 1 down to PCB 2 on the base; the tension
  computed by smajoint_mj.sma is applied through a motor on that tendon (gear -1 pulls).
-->
<mujoco model="smajoint">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.0002" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <default>
    <default class="smajoint">
      <geom contype="0" conaffinity="0"/>
      <site size="0.0004" group="4" rgba="1 0.5 0 1"/>
      <default class="visual">
        <geom group="2" density="0"/>
        <default class="frame">
          <geom type="box" rgba="0.75 0.78 0.82 0.35"/>
        </default>
        <default class="pcb">
          <geom type="box" rgba="0.1 0.45 0.2 1"/>
        </default>
        <default class="housing">
          <geom type="box" rgba="0.55 0.55 0.6 1"/>
        </default>
      </default>
      <!-- Cylinders the wires wrap around: the grooves and the V-groove bearings. -->
      <default class="wrap">
        <geom type="cylinder" group="1" density="0" rgba="0.8 0.6 0.3 1"/>
      </default>
      <!-- Side sites choose the side a wire wraps on (without them a wire can cut through a pulley). -->
      <default class="side">
        <site size="0.0003" group="5" rgba="0 0 1 0.5"/>
      </default>
      <default class="force_wire">
        <tendon width="0.0003" rgba="0.15 0.15 0.15 1"/>
      </default>
      <default class="sma">
        <!-- damping: b_1 = b_2 = 2 N s/m (Table 2, Eq. 14) -->
        <tendon width="0.00035" rgba="0.75 0.75 0.8 1" damping="2"/>
      </default>
      <!-- A force wire does not stretch: a stiff constraint holds its length (a soft one stretched ~10 mm). -->
      <default class="inextensible">
        <equality solref="0.0001 1" solimp="0.9999 0.9999 0.0001"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="smajoint">
      <!-- Frame: 60 x 60 x 180 mm overall (Table 1). -->
      <geom name="base_plate" class="frame" size="0.03 0.03 0.0025" pos="0 0 0.0025"/>
      <geom name="support_plate_1" class="frame" size="0.03 0.0015 0.09" pos="0 -0.0285 0.09"/>
      <geom name="support_plate_2" class="frame" size="0.03 0.0015 0.09" pos="0 0.0285 0.09"/>

      <!-- Sites fixed in the world on the outer side of each groove's wrapped arc. -->
      <site name="side_large_left" class="side" pos="0.011455 -0.013 0.176455"/>
      <site name="side_small_left" class="side" pos="-0.010041 -0.011 0.175041"/>
      <site name="side_large_right" class="side" pos="-0.011455 0.013 0.176455"/>
      <site name="side_small_right" class="side" pos="0.010041 0.011 0.175041"/>

      <!-- PCBs 2 and 4: 17 x 10 x 1.6 mm (Table 1), fixed to the base by the adjustment units. -->
      <body name="pcb_2" pos="0.001 -0.012 0.0122">
        <geom name="pcb_2" class="pcb" size="0.0085 0.005 0.0008" pos="0 0 -0.0008"/>
        <geom name="adjustment_unit_left" class="housing" type="cylinder" size="0.0015 0.0033" pos="0 0 -0.0049"/>
        <site name="sma_anchor_left"/>
      </body>
      <body name="pcb_4" pos="-0.001 0.012 0.0122">
        <geom name="pcb_4" class="pcb" size="0.0085 0.005 0.0008" pos="0 0 -0.0008"/>
        <geom name="adjustment_unit_right" class="housing" type="cylinder" size="0.0015 0.0033" pos="0 0 -0.0049"/>
        <site name="sma_anchor_right"/>
      </body>

      <!-- The double-diameter fixed pulley: J_1 = 1.52 kg mm^2 about its axis (Table 2). -->
      <body name="fixed_pulley" pos="0 0 0.165">
        <inertial pos="0 0 0" mass="0.008" diaginertia="1e-06 1.52e-06 1e-06"/>
        <joint name="pulley_hinge" type="hinge" axis="0 1 0" range="-1.745329 1.745329"/>
        <geom name="shaft" class="visual" type="cylinder" size="0.005 0.0285" zaxis="0 1 0" rgba="0.6 0.6 0.65 1"/>
        <geom name="hub" class="visual" type="cylinder" size="0.009 0.0095" zaxis="0 1 0" rgba="0.85 0.85 0.9 1"/>
        <!-- r_1 = 13.2 mm, r_2 = 11.2 mm (Table 1). Left grooves at y < 0, right at y > 0. -->
        <geom name="groove_large_left" class="wrap" size="0.0132 0.0005" pos="0 -0.013 0" zaxis="0 1 0"/>
        <geom name="groove_small_left" class="wrap" size="0.0112 0.0005" pos="0 -0.011 0" zaxis="0 1 0"/>
        <geom name="groove_large_right" class="wrap" size="0.0132 0.0005" pos="0 0.013 0" zaxis="0 1 0"/>
        <geom name="groove_small_right" class="wrap" size="0.0112 0.0005" pos="0 0.011 0" zaxis="0 1 0"/>
        <!-- Knots sit 10 um outside their groove so the wrap is never ambiguous. -->
        <site name="knot_large_left" pos="0 -0.013 0.01321"/>
        <site name="knot_small_left" pos="0 -0.011 0.01121"/>
        <site name="knot_large_right" pos="0 0.013 0.01321"/>
        <site name="knot_small_right" pos="0 0.011 0.01121"/>
        <site name="angle_marker" pos="0 -0.019 0.008" size="0.001" group="2" rgba="0.9 0.1 0.1 1"/>
      </body>

      <!-- Movable pulley 1: m_1 = 2.56 g (Table 2), V-groove bearing radius r_3 = 4.2 mm (Table 1).
           It hangs midway between the strands, (r1 - r2)/2 off the pulley axis. -->
      <body name="movable_pulley_1" pos="0.001 -0.012 0.11">
        <inertial pos="0 0 0" mass="0.00256" diaginertia="1e-08 1e-08 1e-08"/>
        <joint name="pulley_1_slide" type="slide" axis="0 0 1"/>
        <geom name="bearing_1" class="wrap" size="0.0042 0.0006" zaxis="0 1 0"/>
        <geom name="housing_1" class="housing" size="0.0055 0.003 0.0012" pos="0 0 -0.005"/>
        <site name="bearing_in_1" pos="0.00421 0 0"/>
        <site name="bearing_out_1" pos="-0.00421 0 0"/>
        <site name="side_bearing_1" class="side" pos="0 0 -0.0072"/>
        <site name="force_wire_2_top" pos="0 0 -0.0062"/>
        <!-- PCB 1: 10 x 10 x 1.6 mm (Table 1), hung 10 mm below on force wire 2. -->
        <site name="force_wire_2_bottom" pos="0 0 -0.0162"/>
        <geom name="pcb_1" class="pcb" size="0.005 0.005 0.0008" pos="0 0 -0.017"/>
        <site name="sma_top_left" pos="0 0 -0.0178"/>
      </body>

      <!-- Movable pulley 2, mirrored: its large-groove strand is on the -x side. -->
      <body name="movable_pulley_2" pos="-0.001 0.012 0.11">
        <inertial pos="0 0 0" mass="0.00256" diaginertia="1e-08 1e-08 1e-08"/>
        <joint name="pulley_2_slide" type="slide" axis="0 0 1"/>
        <geom name="bearing_2" class="wrap" size="0.0042 0.0006" zaxis="0 1 0"/>
        <geom name="housing_2" class="housing" size="0.0055 0.003 0.0012" pos="0 0 -0.005"/>
        <site name="bearing_in_2" pos="-0.00421 0 0"/>
        <site name="bearing_out_2" pos="0.00421 0 0"/>
        <site name="side_bearing_2" class="side" pos="0 0 -0.0072"/>
        <site name="force_wire_4_top" pos="0 0 -0.0062"/>
        <site name="force_wire_4_bottom" pos="0 0 -0.0162"/>
        <geom name="pcb_3" class="pcb" size="0.005 0.005 0.0008" pos="0 0 -0.017"/>
        <site name="sma_top_right" pos="0 0 -0.0178"/>
      </body>
    </body>
  </worldbody>

  <tendon>
    <spatial name="force_wire_1" class="force_wire">
      <site site="knot_large_left"/>
      <geom geom="groove_large_left" sidesite="side_large_left"/>
      <site site="bearing_in_1"/>
      <geom geom="bearing_1" sidesite="side_bearing_1"/>
      <site site="bearing_out_1"/>
      <geom geom="groove_small_left" sidesite="side_small_left"/>
      <site site="knot_small_left"/>
    </spatial>
    <spatial name="force_wire_2" class="force_wire">
      <site site="force_wire_2_top"/>
      <site site="force_wire_2_bottom"/>
    </spatial>
    <spatial name="force_wire_3" class="force_wire">
      <site site="knot_large_right"/>
      <geom geom="groove_large_right" sidesite="side_large_right"/>
      <site site="bearing_in_2"/>
      <geom geom="bearing_2" sidesite="side_bearing_2"/>
      <site site="bearing_out_2"/>
      <geom geom="groove_small_right" sidesite="side_small_right"/>
      <site site="knot_small_right"/>
    </spatial>
    <spatial name="force_wire_4" class="force_wire">
      <site site="force_wire_4_top"/>
      <site site="force_wire_4_bottom"/>
    </spatial>
    <!-- Each side's SMA bundle: l = 80 mm at theta = 0 (Table 1). -->
    <spatial name="sma_left" class="sma">
      <site site="sma_top_left"/>
      <site site="sma_anchor_left"/>
    </spatial>
    <spatial name="sma_right" class="sma">
      <site site="sma_top_right"/>
      <site site="sma_anchor_right"/>
    </spatial>
  </tendon>

  <equality>
    <tendon name="force_wire_1_length" class="inextensible" tendon1="force_wire_1"/>
    <tendon name="force_wire_3_length" class="inextensible" tendon1="force_wire_3"/>
  </equality>

  <actuator>
    <!-- ctrl = the bundle's tension in N (n A sigma), set every physics step by smajoint_mj. -->
    <motor name="sma_left" class="smajoint" tendon="sma_left" gear="-1"/>
    <motor name="sma_right" class="smajoint" tendon="sma_right" gear="-1"/>
  </actuator>

  <sensor>
    <jointpos name="theta" joint="pulley_hinge"/>
    <tendonpos name="sma_left_length" tendon="sma_left"/>
    <tendonpos name="sma_right_length" tendon="sma_right"/>
  </sensor>
</mujoco>
