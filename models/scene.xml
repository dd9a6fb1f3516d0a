<!-- Scene for the SMA joint: light, floor, cameras. The joint itself is in smajoint.xml. -->
<mujoco model="smajoint scene">
  <include file="smajoint.xml"/>

  <statistic center="0 0 0.09" extent="0.2"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="90" elevation="-15" offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" width="256" height="256" mark="edge" markrgb="0.8 0.8 0.8"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.1 -0.3 0.4" dir="-0.2 0.6 -0.6" directional="true"/>
    <geom name="floor" type="plane" size="0.2 0.2 0.01" material="grid" contype="0" conaffinity="0"/>
    <camera name="front" pos="0 -0.35 0.1" xyaxes="1 0 0 0 0.3 1"/>
    <camera name="side" pos="0.35 0 0.1" xyaxes="0 1 0 -0.3 0 1"/>
  </worldbody>
</mujoco>
