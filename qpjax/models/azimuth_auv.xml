<!-- An AUV with moving thrusters: two stern azimuth pods on vertical hinges
     (their angles driven by position actuators), a bow tunnel thruster, and two
     fixed vertical thrusters. 20 kg, slightly positive buoyancy (gravcomp on a
     body above the hull, as in rov8.xml), inertia-box drag in water. Thruster
     sites thrust along their z-axis; a pod's thrust axis turns with its hinge. -->
<mujoco model="azimuth_auv">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" density="1000" viscosity="0.0009" integrator="Euler"/>
  <default>
    <geom contype="0" conaffinity="0"/>
    <site size="0.015" rgba="1 0.4 0 1"/>
    <general gear="0 0 1 0 0 0" ctrlrange="-40 60"/>
  </default>
  <worldbody>
    <light pos="0 0 5" dir="0 0 -1" directional="true"/>
    <body name="hull">
      <freejoint name="hull"/>
      <inertial pos="0 0 0" mass="19.0" diaginertia="0.12 1.9 1.9"/>
      <geom type="capsule" fromto="-0.55 0 0 0.55 0 0" size="0.11" rgba="0.9 0.7 0.1 0.7" mass="0"/>
      <body name="buoyancy" pos="-0.0118 0 0.05" gravcomp="20.6">
        <inertial pos="0 0 0" mass="1.0" diaginertia="0.001 0.001 0.001"/>
      </body>
      <body name="pod_left" pos="-0.6 0.15 0">
        <joint name="azimuth_left" type="hinge" axis="0 0 1" range="-2.5 2.5" damping="0.5" armature="0.01"/>
        <inertial pos="0 0 0" mass="0.2" diaginertia="0.0005 0.0005 0.0005"/>
        <geom type="cylinder" fromto="-0.05 0 0 0.05 0 0" size="0.04" rgba="0.3 0.3 0.3 1" mass="0"/>
        <site name="pod_left" pos="0 0 0" zaxis="1 0 0"/>
      </body>
      <body name="pod_right" pos="-0.6 -0.15 0">
        <joint name="azimuth_right" type="hinge" axis="0 0 1" range="-2.5 2.5" damping="0.5" armature="0.01"/>
        <inertial pos="0 0 0" mass="0.2" diaginertia="0.0005 0.0005 0.0005"/>
        <geom type="cylinder" fromto="-0.05 0 0 0.05 0 0" size="0.04" rgba="0.3 0.3 0.3 1" mass="0"/>
        <site name="pod_right" pos="0 0 0" zaxis="1 0 0"/>
      </body>
      <site name="tunnel" pos="0.4 0 0" zaxis="0 1 0"/>
      <site name="vertical_bow" pos="0.35 0 0" zaxis="0 0 1"/>
      <site name="vertical_stern" pos="-0.35 0 0" zaxis="0 0 1"/>
    </body>
  </worldbody>
  <actuator>
    <general name="pod_left" site="pod_left"/>
    <general name="pod_right" site="pod_right"/>
    <general name="tunnel" site="tunnel" ctrlrange="-25 25"/>
    <general name="vertical_bow" site="vertical_bow" ctrlrange="-30 30"/>
    <general name="vertical_stern" site="vertical_stern" ctrlrange="-30 30"/>
    <position name="azimuth_left" joint="azimuth_left" kp="20" ctrlrange="-2.5 2.5"/>
    <position name="azimuth_right" joint="azimuth_right" kp="20" ctrlrange="-2.5 2.5"/>
  </actuator>
</mujoco>
