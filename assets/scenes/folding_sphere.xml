<mujoco model="folding (sphere)">
  <include file="common/tabletop.xml"/>
  <include file="../robots/sphere.xml"/>
  <include file="objects/folding.xml"/>
  <equality>
    <weld name="sphere_grasp_corner_tab" body1="sphere_hand" body2="corner_tab" active="false"/>
  </equality>
</mujoco>
