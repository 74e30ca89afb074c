<!-- An 8-thruster vectored ROV in the style of a BlueROV2 Heavy: 4 horizontal
     thrusters at ±45° and 4 vertical ones, 11.5 kg, slightly positive buoyancy.
     Buoyancy: MJX's fluid model has none, so a light body 6 cm above the hull's
     centre carries it through gravcomp (an upward force at the centre of
     buoyancy, which also gives the righting moment); net +2.3 N at rest.
     Drag: MuJoCo's inertia-box fluid model (water density and viscosity; the
     ellipsoid model, fluidshape, is not implemented in MJX). Current: the
     medium velocity, option wind. Each thruster is a site actuator along the
     site's z-axis, asymmetric limits (T200-like: 50 N forward, 40 N reverse). -->
<mujoco model="rov8">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" density="1000" viscosity="0.0009" wind="0 0 0" integrator="Euler"/>
  <default>
    <geom contype="0" conaffinity="0"/>
    <site size="0.015" rgba="1 0.4 0 1"/>
    <general gear="0 0 1 0 0 0" ctrlrange="-40 50"/>
  </default>
  <worldbody>
    <light pos="0 0 5" dir="0 0 -1" directional="true"/>
    <body name="hull" pos="0 0 0">
      <freejoint name="hull"/>
      <inertial pos="0 0 0" mass="11.0" diaginertia="0.164 0.250 0.296"/>
      <geom type="box" size="0.2285 0.169 0.127" rgba="0.2 0.35 0.8 0.6" mass="0"/>
      <body name="buoyancy" pos="0 0 0.06" gravcomp="23.46">
        <inertial pos="0 0 0" mass="0.5" diaginertia="0.0005 0.0005 0.0005"/>
      </body>
      <site name="t1" pos="0.156 -0.111 0" zaxis="0.7071068 0.7071068 0"/>
      <site name="t2" pos="0.156 0.111 0" zaxis="0.7071068 -0.7071068 0"/>
      <site name="t3" pos="-0.156 -0.111 0" zaxis="0.7071068 -0.7071068 0"/>
      <site name="t4" pos="-0.156 0.111 0" zaxis="0.7071068 0.7071068 0"/>
      <site name="t5" pos="0.12 -0.218 0.02" zaxis="0 0 1"/>
      <site name="t6" pos="0.12 0.218 0.02" zaxis="0 0 1"/>
      <site name="t7" pos="-0.12 -0.218 0.02" zaxis="0 0 1"/>
      <site name="t8" pos="-0.12 0.218 0.02" zaxis="0 0 1"/>
    </body>
  </worldbody>
  <actuator>
    <general name="t1" site="t1"/>
    <general name="t2" site="t2"/>
    <general name="t3" site="t3"/>
    <general name="t4" site="t4"/>
    <general name="t5" site="t5"/>
    <general name="t6" site="t6"/>
    <general name="t7" site="t7"/>
    <general name="t8" site="t8"/>
  </actuator>
</mujoco>
