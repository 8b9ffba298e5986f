<mujoco model="pick-n-place (ur5)">
  <include file="common/tabletop.xml"/>
  <include file="../robots/ur5.xml"/>
  <include file="objects/pick_n_place.xml"/>
</mujoco>
