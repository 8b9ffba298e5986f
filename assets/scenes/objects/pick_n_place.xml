<!-- Pick-n-place objects: a red mug (free body) and a green plate (a mocap
     body, placed at reset). The mug is a solid cylinder with a handle on +y. -->
<mujoco model="pick-n-place objects">
  <asset>
    <material name="mug_red" rgba="0.82 0.12 0.1 1" specular="0.3" shininess="0.5"/>
    <material name="plate_green" rgba="0.15 0.65 0.2 1" specular="0.2"/>
  </asset>
  <worldbody>
    <body name="mug" pos="0.55 -0.04 0.045">
      <freejoint name="mug_free"/>
      <geom name="mug_body" type="cylinder" size="0.033 0.045" material="mug_red" mass="0.25"
            friction="1.2 0.01 0.001" condim="4"/>
      <geom name="mug_handle" type="box" pos="0 0.043 0.005" size="0.006 0.012 0.025" material="mug_red" mass="0.02"/>
      <site name="mug_bottom" pos="0 0 -0.045" size="0.004" group="5"/>
      <site name="mug_top" pos="0 0 0.045" size="0.004" group="5"/>
    </body>
    <body name="plate" mocap="true" pos="0.55 0.28 0.005">
      <geom name="plate" type="cylinder" size="0.085 0.005" material="plate_green" friction="1 0.01 0.001"/>
      <site name="plate_top" pos="0 0 0.005" size="0.004" group="5"/>
    </body>
  </worldbody>
</mujoco>
