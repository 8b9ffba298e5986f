<!-- Pivoting objects: a grey wall (a mocap body, placed at reset) whose
     face looks toward -y (0.22 m tall, taller than the standing peg), and an orange peg (free body) lying on the table
     along y with its far end against the wall. The peg is 0.14 m long, 0.04 m
     wide (x, so that it does not roll sideways) and 0.03 m thick; its long axis is its local y, origin at its
     centre. Seen from the camera (+x), the peg pivots in the image plane. -->
<mujoco model="pivoting objects">
  <asset>
    <texture name="wall_grain" type="2d" builtin="flat" rgb1="0.62 0.64 0.68" rgb2="0.55 0.57 0.6" mark="random" random="0.1" markrgb="0.5 0.52 0.55" width="128" height="128"/>
    <material name="wall_grey" texture="wall_grain" specular="0.1"/>
    <material name="peg_orange" rgba="0.95 0.5 0.08 1" specular="0.3" shininess="0.4"/>
    <material name="peg_tip" rgba="0.55 0.2 0.6 1" specular="0.3"/>
  </asset>
  <worldbody>
    <body name="wall" mocap="true" pos="0.52 0.22 0.11">
      <!-- face at the body's y - 0.02 -->
      <geom name="wall" type="box" size="0.16 0.02 0.11" material="wall_grey" contype="1" conaffinity="1" condim="3" friction="0.5 0.01 0.001"/>
      <site name="wall_face" pos="0 -0.02 -0.11" size="0.004" group="5"/>
    </body>
    <body name="peg" pos="0.52 0.13 0.015">
      <freejoint name="peg_free"/>
      <geom name="peg" type="box" size="0.02 0.07 0.015" material="peg_orange" mass="0.06" condim="4" friction="1.0 0.01 0.001"/>
      <!-- a purple band at the pushed end (B, local -y), for the eye and the flow -->
      <geom name="peg_band" type="box" pos="0 -0.062 0" size="0.0202 0.008 0.0152" material="peg_tip" contype="0" conaffinity="0" mass="0.001"/>
      <site name="peg_end_b" pos="0 -0.07 0" size="0.004" group="5"/>
      <site name="peg_end_a" pos="0 0.07 0" size="0.004" group="5"/>
    </body>
  </worldbody>
</mujoco>
