<!-- The 3-joint arm (arm3.xml) among obstacles, for collision avoidance: a
     pedestal under the arm, a sphere and a box in its workspace. The arm's
     capsules are its collision geoms; every geom here is named. -->
<mujoco model="arm3_scene">
  <include file="arm3.xml"/>
  <worldbody>
    <geom name="pedestal" type="box" pos="0 0 0.05" size="0.1 0.1 0.05" rgba="0.4 0.4 0.45 1"/>
    <geom name="ball" type="sphere" pos="0.3 0.15 0.45" size="0.07" rgba="0.8 0.3 0.3 1"/>
    <geom name="block" type="box" pos="0.3 -0.25 0.1" size="0.06 0.06 0.1" rgba="0.3 0.5 0.8 1"/>
  </worldbody>
</mujoco>
