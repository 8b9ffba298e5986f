<mujoco model="pouring (ur5)">
  <include file="common/tabletop.xml"/>
  <include file="../robots/ur5.xml"/>
  <include file="objects/pouring.xml"/>
</mujoco>
