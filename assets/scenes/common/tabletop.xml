<!-- The Im2Flow2Act-style tabletop shared by the sphere and UR5 scenes:
     table top at z = 0 centred at (0.58, -0.04), robot base at the origin,
     Im2Flow2Act's front camera (1.2178, 0.0298, 0.5278), fovy 42.5, looking at
     (0.5, -0.05, 0), and genflow's wider "overview" camera. Angles in radians. -->
<mujoco model="tabletop">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <size memory="20M"/>

  <visual>
    <global offwidth="640" offheight="640"/>
    <quality shadowsize="1024"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
    <map znear="0.01" zfar="50"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.75 0.8 0.86" rgb2="0.35 0.4 0.45" width="256" height="256"/>
    <texture name="wood" type="2d" builtin="flat" rgb1="0.62 0.47 0.32" rgb2="0.5 0.36 0.24" mark="random" random="0.25" markrgb="0.45 0.33 0.22" width="512" height="512"/>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.32 0.33 0.35" rgb2="0.26 0.27 0.29" width="512" height="512"/>
    <material name="table_top" texture="wood" texrepeat="3 3" specular="0.1" shininess="0.2"/>
    <material name="table_leg" rgba="0.3 0.25 0.2 1"/>
    <material name="floor" texture="floor" texrepeat="8 8"/>
  </asset>

  <default>
    <default class="scene">
      <geom contype="1" conaffinity="1" condim="3" friction="0.8 0.01 0.001"/>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.6 0.2 1.8" dir="0 0 -1" directional="true" diffuse="0.55 0.55 0.55" specular="0.1 0.1 0.1" castshadow="true"/>
    <light name="fill" pos="1.5 -0.8 1.2" dir="-0.7 0.5 -0.6" directional="true" diffuse="0.2 0.2 0.22" castshadow="false"/>
    <geom name="floor" class="scene" type="plane" pos="0 0 -0.75" size="3 3 0.05" material="floor"/>
    <body name="table" pos="0.58 -0.04 0" childclass="scene">
      <geom name="table_top" type="box" pos="0 0 -0.02" size="0.4 0.5 0.02" material="table_top"/>
      <geom name="table_leg1" type="box" pos="0.35 0.45 -0.385" size="0.025 0.025 0.365" material="table_leg"/>
      <geom name="table_leg2" type="box" pos="-0.35 0.45 -0.385" size="0.025 0.025 0.365" material="table_leg"/>
      <geom name="table_leg3" type="box" pos="0.35 -0.45 -0.385" size="0.025 0.025 0.365" material="table_leg"/>
      <geom name="table_leg4" type="box" pos="-0.35 -0.45 -0.385" size="0.025 0.025 0.365" material="table_leg"/>
    </body>
    <camera name="front" pos="1.2178 0.0298 0.5278" xyaxes="-0.1105 0.9939 0 -0.5864 -0.0652 0.8074" fovy="42.5"/>
    <!-- genflow's default task camera: the same fovy, further back, so that
         every task's object and goal ranges and the robot are in view. -->
    <camera name="overview" pos="1.45 -0.04 0.80" xyaxes="0 1 0 -0.6441 0 0.7649" fovy="42.5"/>
    <!-- Straight down over the tabletop tasks' object and goal ranges: the
         image holds the table's x and y and no height (`rl.camera: top`). -->
    <camera name="top" pos="0.58 0.08 1.05" xyaxes="0 1 0 -1 0 0" fovy="42.5"/>
    <!-- A small marker for camera tests; hidden in group 5 unless shown. -->
    <body name="marker" mocap="true" pos="0.55 0 0.1">
      <geom name="marker" type="sphere" size="0.012" rgba="1 0 1 1" contype="0" conaffinity="0" group="5"/>
    </body>
  </worldbody>
</mujoco>
