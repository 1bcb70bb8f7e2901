<!-- The pool scene: STAR facing its navigation target (vehicle and target files stand alone too). -->
<mujoco model="star_pool">
  <include file="target.xml"/>
  <include file="star.xml"/>
  <include file="occluder.xml"/>
</mujoco>
