<mujoco model="pouring (sphere)">
  <include file="common/tabletop.xml"/>
  <include file="../robots/sphere.xml"/>
  <include file="objects/pouring.xml"/>
  <!-- torquescale 0: the hand holds the mug's centre but not its
       orientation, so that the mug can be tipped against the bowl's rim. -->
  <equality>
    <weld name="sphere_grasp_mug" body1="sphere_hand" body2="mug" active="false" torquescale="0"/>
  </equality>
</mujoco>
