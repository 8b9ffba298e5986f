<!-- Folding objects: a purple cloth, a MuJoCo flexcomp grid of 7 x 7
     vertices 0.2 m on a side (vertex bodies cloth_0 .. cloth_48, each with
     three slide joints; cloth_0 is the -x/-y corner, cloth_48 the opposite
     one), held together by edge length constraints. The cloth collides only
     with an invisible plane on the table top (contact bits 2), which keeps
     it cheap: flex-against-box contacts cost ten times as much.
     A small yellow tab (free body) is tied to corner cloth_0 by a connect
     constraint: robots grasp the tab (the sphere's weld and the UR5's finger
     contacts need a rigid geom; flex contacts report none). -->
<mujoco model="folding objects">
  <asset>
    <material name="tab_yellow" rgba="0.95 0.8 0.1 1" specular="0.3"/>
  </asset>
  <worldbody>
    <geom name="cloth_floor" type="plane" size="0.4 0.5 0.01" pos="0.58 -0.04 0" contype="2" conaffinity="2" rgba="0 0 0 0"/>
    <flexcomp name="cloth" type="grid" count="7 7 1" spacing="0.0333333 0.0333333 0.0333333" pos="0.38 0.2 0.003"
              radius="0.003" dim="2" mass="0.05" rgba="0.55 0.25 0.75 1">
      <edge equality="true" damping="0.01"/>
      <contact contype="2" conaffinity="2" condim="3" friction="0.8" selfcollide="none"/>
    </flexcomp>
    <body name="corner_tab" pos="0.28 0.1 0.012">
      <freejoint name="corner_tab_free"/>
      <geom name="corner_tab" type="box" size="0.01 0.01 0.012" material="tab_yellow" mass="0.004" condim="4" friction="1.2 0.01 0.001"/>
    </body>
  </worldbody>
  <equality>
    <connect name="tab_to_corner" body1="corner_tab" body2="cloth_0" anchor="0 0 -0.009"/>
  </equality>
</mujoco>
