<mujoco model="pick-n-place (sphere)">
  <include file="common/tabletop.xml"/>
  <include file="../robots/sphere.xml"/>
  <include file="objects/pick_n_place.xml"/>
  <equality>
    <weld name="sphere_grasp_mug" body1="sphere_hand" body2="mug" active="false"/>
  </equality>
</mujoco>
