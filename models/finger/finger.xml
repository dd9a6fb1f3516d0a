<!--
  A three-joint tendon-driven finger: proximal, middle and distal phalanges on three hinges
  (MCP, PIP, DIP), each flexed by its own SMA bundle and extended by a torsion spring in the
  joint. Units: SI. Every value and its source: README.md beside this file.

  The finger lies in the horizontal plane (hinge axes along z, so gravity does not load the
  joints): it points along +x, the palmar side is +y, and flexion is a positive rotation (the tip
  moves toward +y). Each flexor tendon leaves the palm's sheath at `palm_sheath` (its SMA wire runs
  on in the forearm, in series), wraps a 5 mm cylinder on the palmar side of every joint it crosses
  and is inserted on its phalanx: flexor_mcp on the proximal, flexor_pip on the middle, flexor_dip
  on the distal phalanx. Heating flexor_dip flexes all three joints.
  Each joint spring's reference (springref) is set so that at q = 0 it balances the pre-tension of
  the tendons crossing that joint (5 MPa x pi 0.31^2/4 mm^2 = 0.37738 N each, 5 mm moment arm):
  the finger starts at rest, straight.
-->
<mujoco model="finger">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0"/>
    <site size="0.0008" rgba="1 0.5 0 1"/>
    <default class="bone">
      <geom type="capsule" size="0.007" rgba="0.85 0.8 0.7 1" density="0"/>
    </default>
    <default class="pulley">
      <geom type="cylinder" size="0.005 0.004" rgba="0.8 0.6 0.3 0.6" density="0"/>
    </default>
    <default class="side">
      <site size="0.0005" rgba="0 0 1 0.5"/>
    </default>
    <default class="sma">
      <tendon width="0.0004" rgba="0.75 0.75 0.8 1" damping="2"/>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.05 0 0.4" dir="0 0 -1" directional="true"/>
    <camera name="top" pos="0.04 0.02 0.25" xyaxes="1 0 0 0 1 0"/>
    <geom name="palm" type="box" size="0.03 0.02 0.008" pos="-0.032 0 0" rgba="0.75 0.78 0.82 1"/>
    <site name="palm_sheath" pos="-0.015 0 0"/>
    <geom name="mcp_pulley" class="pulley" pos="0 0 0"/>
    <site name="mcp_side" class="side" pos="0 0.008 0"/>
    <body name="proximal" pos="0 0 0">
      <inertial pos="0.0225 0 0" mass="0.010" diaginertia="2.5e-7 1.7e-6 1.7e-6"/>
      <joint name="mcp" type="hinge" axis="0 0 1" range="-0.3 1.6" stiffness="0.05"
             springref="-0.11321515" damping="0.001"/>
      <geom name="proximal_bone" class="bone" fromto="0 0 0 0.045 0 0"/>
      <site name="flexor_mcp_insert" pos="0.012 0 0"/>
      <site name="proximal_sheath" pos="0.033 0 0"/>
      <geom name="pip_pulley" class="pulley" pos="0.045 0 0"/>
      <site name="pip_side" class="side" pos="0.045 0.008 0"/>
      <body name="middle" pos="0.045 0 0">
        <inertial pos="0.0125 0 0" mass="0.005" diaginertia="1.2e-7 2.6e-7 2.6e-7"/>
        <joint name="pip" type="hinge" axis="0 0 1" range="-0.3 1.6" stiffness="0.03"
               springref="-0.12579461" damping="0.001"/>
        <geom name="middle_bone" class="bone" fromto="0 0 0 0.025 0 0" size="0.006"/>
        <site name="flexor_pip_insert" pos="0.010 0 0"/>
        <site name="middle_sheath" pos="0.013 0 0"/>
        <geom name="dip_pulley" class="pulley" pos="0.025 0 0"/>
        <site name="dip_side" class="side" pos="0.025 0.008 0"/>
        <body name="distal" pos="0.025 0 0">
          <inertial pos="0.010 0 0" mass="0.003" diaginertia="6e-8 1e-7 1e-7"/>
          <joint name="dip" type="hinge" axis="0 0 1" range="-0.3 1.6" stiffness="0.02"
                 springref="-0.09434596" damping="0.001"/>
          <geom name="distal_bone" class="bone" fromto="0 0 0 0.020 0 0" size="0.005"/>
          <site name="flexor_dip_insert" pos="0.010 0 0"/>
          <site name="fingertip" pos="0.020 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <spatial name="flexor_mcp" class="sma">
      <site site="palm_sheath"/>
      <geom geom="mcp_pulley" sidesite="mcp_side"/>
      <site site="flexor_mcp_insert"/>
    </spatial>
    <spatial name="flexor_pip" class="sma">
      <site site="palm_sheath"/>
      <geom geom="mcp_pulley" sidesite="mcp_side"/>
      <site site="flexor_mcp_insert"/>
      <site site="proximal_sheath"/>
      <geom geom="pip_pulley" sidesite="pip_side"/>
      <site site="flexor_pip_insert"/>
    </spatial>
    <spatial name="flexor_dip" class="sma">
      <site site="palm_sheath"/>
      <geom geom="mcp_pulley" sidesite="mcp_side"/>
      <site site="flexor_mcp_insert"/>
      <site site="proximal_sheath"/>
      <geom geom="pip_pulley" sidesite="pip_side"/>
      <site site="flexor_pip_insert"/>
      <site site="middle_sheath"/>
      <geom geom="dip_pulley" sidesite="dip_side"/>
      <site site="flexor_dip_insert"/>
    </spatial>
  </tendon>

  <sensor>
    <jointpos name="mcp" joint="mcp"/>
    <jointpos name="pip" joint="pip"/>
    <jointpos name="dip" joint="dip"/>
  </sensor>
</mujoco>
