<!-- A 4-joint arm as public arm models come: a continuous base joint
     (limited="false"), position servos whose ctrlrange is a joint angle,
     force limits on two servos only (forcerange), the implicit integrator, a
     mesh geom on the base, contacts on, no velocity limits in the model.
     The controllers must work on it with their defaults. Site "tip". -->
<mujoco model="servo_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicit"/>
  <asset>
    <mesh name="base_plate" vertex="-0.08 -0.08 0  0.08 -0.08 0  0.08 0.08 0  -0.08 0.08 0
                                   -0.06 -0.06 0.05  0.06 -0.06 0.05  0.06 0.06 0.05  -0.06 0.06 0.05"/>
  </asset>
  <default>
    <joint armature="0.02" damping="0.5"/>
    <geom type="capsule" size="0.035"/>
    <position kp="80" kv="4"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.05"/>
    <body name="base">
      <geom type="mesh" mesh="base_plate" mass="1.5"/>
      <body name="turntable" pos="0 0 0.05">
        <joint name="base_yaw" axis="0 0 1" limited="false"/>
        <inertial pos="0 0 0.05" mass="0.8" diaginertia="0.004 0.004 0.003"/>
        <geom fromto="0 0 0 0 0 0.15"/>
        <body name="upper_arm" pos="0 0 0.15">
          <joint name="shoulder" axis="0 1 0" range="-1.8 1.8"/>
          <inertial pos="0.14 0 0" mass="0.7" diaginertia="0.0015 0.006 0.006"/>
          <geom fromto="0 0 0 0.28 0 0"/>
          <body name="forearm" pos="0.28 0 0">
            <joint name="elbow" axis="0 1 0" range="-2.4 2.4"/>
            <inertial pos="0.11 0 0" mass="0.45" diaginertia="0.0008 0.003 0.003"/>
            <geom fromto="0 0 0 0.22 0 0"/>
            <body name="wrist" pos="0.22 0 0">
              <joint name="wrist" axis="1 0 0" range="-2.9 2.9"/>
              <inertial pos="0.04 0 0" mass="0.2" diaginertia="0.0002 0.0002 0.0002"/>
              <geom fromto="0 0 0 0.08 0 0" size="0.025"/>
              <site name="tip" pos="0.08 0 0.03"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="base_yaw" joint="base_yaw" ctrlrange="-6.28 6.28"/>
    <position name="shoulder" joint="shoulder" ctrlrange="-1.8 1.8" forcerange="-30 30"/>
    <position name="elbow" joint="elbow" ctrlrange="-2.4 2.4" forcerange="-15 15"/>
    <position name="wrist" joint="wrist" ctrlrange="-2.9 2.9"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 0.4 0.8 0" ctrl="0 0.4 0.8 0"/>
  </keyframe>
</mujoco>
