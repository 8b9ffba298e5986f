<mujoco model="pivoting (ur5)">
  <include file="common/tabletop.xml"/>
  <include file="../robots/ur5.xml"/>
  <include file="objects/pivoting.xml"/>
</mujoco>
