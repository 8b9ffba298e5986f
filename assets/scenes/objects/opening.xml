<!-- Opening objects: a white cabinet (a mocap body, placed and turned at
     reset) with one sliding blue drawer and a brass bar handle.
     Cabinet frame: origin at the centre of the drawer's closed front face,
     local +x = the direction the drawer pulls out (its own axis), local z
     up. The carcass is 0.16 m deep and reaches 0.25 m down, into the table,
     so that one cabinet serves every drawer height of the reset range (the
     table hides what is below; a mocap body does not collide with it). -->
<mujoco model="opening objects">
  <asset>
    <texture name="cabinet_grain" type="2d" builtin="flat" rgb1="0.88 0.87 0.84" rgb2="0.8 0.79 0.76" mark="random" random="0.08" markrgb="0.76 0.75 0.72" width="128" height="128"/>
    <material name="cabinet_white" texture="cabinet_grain" specular="0.2" shininess="0.3"/>
    <material name="drawer_blue" rgba="0.16 0.36 0.75 1" specular="0.3" shininess="0.4"/>
    <material name="drawer_inner" rgba="0.55 0.6 0.7 1"/>
    <material name="handle_brass" rgba="0.9 0.68 0.15 1" specular="0.6" shininess="0.8"/>
  </asset>
  <default>
    <default class="cabinet">
      <geom type="box" material="cabinet_white" contype="1" conaffinity="1" condim="3" friction="0.6 0.01 0.001"/>
    </default>
    <default class="drawer">
      <geom type="box" material="drawer_blue" contype="1" conaffinity="1" condim="3" friction="0.6 0.01 0.001" mass="0.1"/>
    </default>
  </default>
  <worldbody>
    <body name="cabinet" mocap="true" pos="0.53 -0.36 0.1" quat="0.7071068 0 0 0.7071068" childclass="cabinet">
      <!-- carcass: top, bottom (into the table), sides, back -->
      <geom name="cabinet_top" pos="-0.08 0 0.06" size="0.08 0.145 0.015"/>
      <geom name="cabinet_base" pos="-0.08 0 -0.155" size="0.08 0.145 0.11"/>
      <geom name="cabinet_left" pos="-0.08 0.135 -0.02" size="0.08 0.01 0.07"/>
      <geom name="cabinet_right" pos="-0.08 -0.135 -0.02" size="0.08 0.01 0.07"/>
      <geom name="cabinet_back" pos="-0.155 0 -0.02" size="0.005 0.145 0.07"/>
      <site name="cabinet_origin" pos="0 0 0" size="0.004" group="5"/>
      <body name="drawer" pos="0 0 0" childclass="drawer">
        <joint name="drawer_slide" type="slide" axis="1 0 0" range="0 0.13" damping="4" frictionloss="0.3" armature="0.05"/>
        <geom name="drawer_front" pos="-0.0075 0 0" size="0.0075 0.124 0.044"/>
        <geom name="drawer_bottom" pos="-0.075 0 -0.036" size="0.065 0.115 0.005" material="drawer_inner"/>
        <geom name="drawer_left" pos="-0.075 0.118 -0.01" size="0.065 0.005 0.028" material="drawer_inner"/>
        <geom name="drawer_right" pos="-0.075 -0.118 -0.01" size="0.065 0.005 0.028" material="drawer_inner"/>
        <geom name="drawer_back" pos="-0.14 0 -0.01" size="0.005 0.115 0.028" material="drawer_inner"/>
        <geom name="handle_post_l" type="cylinder" pos="0.04 0.05 0" zaxis="1 0 0" size="0.006 0.04" material="handle_brass" mass="0.02"/>
        <geom name="handle_post_r" type="cylinder" pos="0.04 -0.05 0" zaxis="1 0 0" size="0.006 0.04" material="handle_brass" mass="0.02"/>
        <geom name="handle_bar" type="capsule" pos="0.08 0 0" zaxis="0 1 0" size="0.009 0.056" material="handle_brass" mass="0.03" friction="1.2 0.01 0.001" condim="4"/>
        <site name="handle" pos="0.08 0 0" size="0.004" group="5"/>
      </body>
    </body>
  </worldbody>
</mujoco>
