<!-- Pivoting objects: a grey wall (a mocap body, placed at reset) whose
     face looks toward -y (0.22 m tall, taller than the standing peg) with a
     low dark ledge at its foot, and an orange peg (free body) lying on the table
     along y with its far end against the ledge. The peg is 0.14 m long, 0.04 m
     wide (x, so that it does not roll sideways) and 0.03 m thick, with a
     flat, weighted foot (end A) and a half-round purple nose (end B); its
     long axis is its local y, origin at its centre. Seen from the camera (+x), the peg pivots in the image plane. -->
<mujoco model="pivoting objects">
  <asset>
    <texture name="wall_grain" type="2d" builtin="flat" rgb1="0.62 0.64 0.68" rgb2="0.55 0.57 0.6" mark="random" random="0.1" markrgb="0.5 0.52 0.55" width="128" height="128"/>
    <material name="wall_grey" texture="wall_grain" specular="0.1"/>
    <material name="ledge_dark" rgba="0.32 0.34 0.38 1" specular="0.1"/>
    <material name="peg_orange" rgba="0.95 0.5 0.08 1" specular="0.3" shininess="0.4"/>
    <material name="peg_tip" rgba="0.55 0.2 0.6 1" specular="0.3"/>
  </asset>
  <worldbody>
    <body name="wall" mocap="true" pos="0.52 0.22 0.11">
      <!-- face at the body's y - 0.02 -->
      <geom name="wall" type="box" size="0.16 0.02 0.11" material="wall_grey" contype="1" conaffinity="1" condim="3" friction="0.5 0.01 0.001"/>
      <!-- the ledge: a low step (8 mm tall) out of the wall's foot, 32 mm deep.
           The peg's far end rests against its front edge and pivots about it
           (instead of sliding to the wall), and the standing peg's foot sits
           on it, its top leaning on the wall a few degrees past vertical -->
      <geom name="ledge" type="box" pos="0 -0.036 -0.106" size="0.16 0.016 0.004" material="ledge_dark" contype="1" conaffinity="1" condim="4" friction="1.0 0.01 0.001"/>
      <site name="wall_face" pos="0 -0.02 -0.11" size="0.004" group="5"/>
    </body>
    <body name="peg" pos="0.52 0.13 0.015">
      <freejoint name="peg_free"/>
      <!-- the body: a box from end A (local +y, the flat foot) to the rounded end B -->
      <geom name="peg" type="box" pos="0 0.0075 0" size="0.02 0.0625 0.015" material="peg_orange" mass="0.03" condim="4" friction="1.0 0.01 0.001"/>
      <!-- end B: a half-round nose (a capsule along x, 0.04 m long), purple for the eye
           and the flow. Pushed level with its axis, the push passes through
           the axis whichever way the peg leans, so it lifts B about the
           ledge's edge from the first tilt to past vertical -->
      <geom name="peg_nose" type="capsule" pos="0 -0.055 0" quat="0.7071068 0 0.7071068 0" size="0.015 0.005" material="peg_tip" mass="0.01" condim="4" friction="1.0 0.01 0.001"/>
      <!-- a weight inside the foot (end A): it keeps end A down on the table
           and against the ledge while B is lifted -->
      <geom name="peg_weight" type="box" pos="0 0.05 0" size="0.018 0.018 0.013" material="peg_orange" contype="0" conaffinity="0" mass="0.1"/>
      <site name="peg_end_b" pos="0 -0.07 0" size="0.004" group="5"/>
      <site name="peg_end_a" pos="0 0.07 0" size="0.004" group="5"/>
    </body>
  </worldbody>
</mujoco>
