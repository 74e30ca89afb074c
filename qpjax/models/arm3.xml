<!-- A small 3-joint arm (yaw, pitch, pitch) for fast tests: torque actuators,
     joint, velocity and torque limits, a site "tip". -->
<mujoco model="arm3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="Euler"/>
  <custom>
    <numeric name="velocity_limit" data="2.0 2.0 2.5"/>
  </custom>
  <default>
    <joint armature="0.05" damping="0"/>
    <geom type="capsule" size="0.04" contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <body name="base">
      <body name="link1" pos="0 0 0.1">
        <joint name="yaw" axis="0 0 1" range="-2.9 2.9" actuatorfrcrange="-20 20"/>
        <inertial pos="0 0 0.1" mass="1.0" diaginertia="0.01 0.01 0.005"/>
        <geom fromto="0 0 0 0 0 0.2"/>
        <body name="link2" pos="0 0 0.2">
          <joint name="shoulder" axis="0 1 0" range="-2.0 2.0" actuatorfrcrange="-20 20"/>
          <inertial pos="0.15 0 0" mass="0.8" diaginertia="0.002 0.008 0.008"/>
          <geom fromto="0 0 0 0.3 0 0"/>
          <body name="link3" pos="0.3 0 0">
            <joint name="elbow" axis="0 1 0" range="-2.5 2.5" actuatorfrcrange="-10 10"/>
            <inertial pos="0.12 0 0" mass="0.5" diaginertia="0.001 0.004 0.004"/>
            <geom fromto="0 0 0 0.25 0 0"/>
            <site name="tip" pos="0.25 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="yaw" joint="yaw" ctrlrange="-20 20"/>
    <motor name="shoulder" joint="shoulder" ctrlrange="-20 20"/>
    <motor name="elbow" joint="elbow" ctrlrange="-10 10"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 0.3 0.6"/>
  </keyframe>
</mujoco>
