<!--
  A moving occluder for the occlusion scenario: a dark bar (a diver's arm, a manipulator)
  between the camera and the target. A mocap body: the twin moves it from the scenario's
  [[occluder]] path (star_twin/twin/plant.py Twin.set_occluder_path); it is parked far
  outside the camera's view otherwise. No contacts, no mass: it only hides pixels.
-->
<mujoco model="occluder">
  <compiler angle="radian"/>
  <asset>
    <material name="occluder_dark" rgba="0.05 0.05 0.05 1" specular="0" shininess="0"/>
  </asset>
  <default>
    <default class="occluder">
      <geom type="box" contype="0" conaffinity="0" group="0" material="occluder_dark"/>
    </default>
  </default>
  <worldbody>
    <body name="occluder" mocap="true" pos="0 0 20">
      <geom name="occluder_bar" class="occluder" size="0.01 0.03 0.3"/>
    </body>
  </worldbody>
</mujoco>
