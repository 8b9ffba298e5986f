<mujoco model="opening (sphere)">
  <include file="common/tabletop.xml"/>
  <include file="../robots/sphere.xml"/>
  <include file="objects/opening.xml"/>
  <equality>
    <weld name="sphere_grasp_drawer" body1="sphere_hand" body2="drawer" active="false"/>
  </equality>
</mujoco>
