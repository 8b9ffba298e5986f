<!-- The sphere "hand": a floating sphere moved in x, y, z by position
     actuators on three slide joints (gravity compensated). It grasps by
     activating a weld to the object it touches: the task scene declares one
     weld per graspable body, named "sphere_grasp_<body>", body1 = sphere_hand. -->
<mujoco model="sphere">
  <default>
    <default class="sphere">
      <joint type="slide" damping="0" armature="0.01" limited="true"/>
      <position kp="600" dampratio="1" ctrllimited="true"/>
    </default>
  </default>
  <worldbody>
    <body name="sphere_base" pos="0 0 0">
      <body name="sphere_hand" pos="0 0 0" gravcomp="1" childclass="sphere">
        <joint name="sphere_x" axis="1 0 0" range="0.2 1.0"/>
        <joint name="sphere_y" axis="0 1 0" range="-0.55 0.5"/>
        <joint name="sphere_z" axis="0 0 1" range="0.0 0.6"/>
        <geom name="sphere_hand" type="sphere" size="0.03" rgba="0.95 0.78 0.62 1" mass="0.5"
              friction="1.5 0.02 0.002" condim="4"/>
        <site name="sphere_tcp" pos="0 0 0" size="0.005" group="5"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="sphere_x_act" class="sphere" joint="sphere_x" ctrlrange="0.2 1.0"/>
    <position name="sphere_y_act" class="sphere" joint="sphere_y" ctrlrange="-0.55 0.5"/>
    <position name="sphere_z_act" class="sphere" joint="sphere_z" ctrlrange="0.0 0.6"/>
  </actuator>
</mujoco>
