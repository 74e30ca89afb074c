<!-- A 7-DoF arm with the Franka Emika Panda's published kinematics (modified DH,
     Franka's documentation), joint position, velocity and torque limits, and the
     identified link inertias of Gaydarov et al. (as in franka_ros). Primitive
     geoms only, collisions disabled (contype = conaffinity = 0): the controller
     needs none and MJX then compiles fast. Torque actuators, one per joint.
     Velocity limits (rad/s) are in the custom numeric "velocity_limit".
     Sites "flange" (the DH flange) and "hand" (the TCP of the Franka hand). -->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="Euler"/>
  <custom>
    <numeric name="velocity_limit" data="2.175 2.175 2.175 2.175 2.61 2.61 2.61"/>
  </custom>
  <default>
    <joint axis="0 0 1" armature="0.1" damping="0"/>
    <geom type="capsule" contype="0" conaffinity="0" rgba="0.92 0.92 0.95 1" size="0.06"/>
    <motor gear="1"/>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="1 1 0.05" rgba="0.3 0.35 0.4 1"/>
    <body name="link0">
      <inertial pos="-0.041 0 0.05" mass="0.63" diaginertia="0.003 0.003 0.003"/>
      <geom fromto="0 0 0 0 0 0.2" size="0.07" rgba="0.3 0.3 0.3 1"/>
      <body name="link1" pos="0 0 0.333">
        <inertial pos="0.003875 0.002081 -0.04762" mass="4.970684"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="joint1" range="-2.8973 2.8973" actuatorfrcrange="-87 87"/>
        <geom fromto="0 0 -0.15 0 0 0"/>
        <body name="link2" quat="0.7071068 -0.7071068 0 0">
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="joint2" range="-1.7628 1.7628" actuatorfrcrange="-87 87"/>
          <geom fromto="0 0 0 0 -0.2 0"/>
          <body name="link3" pos="0 -0.316 0" quat="0.7071068 0.7071068 0 0">
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="joint3" range="-2.8973 2.8973" actuatorfrcrange="-87 87"/>
            <geom fromto="0 0 -0.12 0.0825 0 0" size="0.055"/>
            <body name="link4" pos="0.0825 0 0" quat="0.7071068 0.7071068 0 0">
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="joint4" range="-3.0718 -0.0698" actuatorfrcrange="-87 87"/>
              <geom fromto="0 0 0 -0.0825 0.12 0" size="0.055"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.7071068 -0.7071068 0 0">
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="joint5" range="-2.8973 2.8973" actuatorfrcrange="-12 12"/>
                <geom fromto="0 0 -0.25 0 0.05 0" size="0.05"/>
                <body name="link6" quat="0.7071068 0.7071068 0 0">
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="joint6" range="-0.0175 3.7525" actuatorfrcrange="-12 12"/>
                  <geom fromto="0 0 0 0.088 0 0" size="0.045"/>
                  <body name="link7" pos="0.088 0 0" quat="0.7071068 0.7071068 0 0">
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="joint7" range="-2.8973 2.8973" actuatorfrcrange="-12 12"/>
                    <geom fromto="0 0 0 0 0 0.1" size="0.04"/>
                    <site name="flange" pos="0 0 0.107"/>
                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834">
                      <inertial pos="0 0 0.03" mass="0.73" diaginertia="0.001 0.0025 0.0017"/>
                      <geom type="box" pos="0 0 0.03" size="0.02 0.09 0.03" rgba="0.9 0.9 0.9 1"/>
                      <site name="tcp" pos="0 0 0.1034"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="joint1" joint="joint1" ctrlrange="-87 87"/>
    <motor name="joint2" joint="joint2" ctrlrange="-87 87"/>
    <motor name="joint3" joint="joint3" ctrlrange="-87 87"/>
    <motor name="joint4" joint="joint4" ctrlrange="-87 87"/>
    <motor name="joint5" joint="joint5" ctrlrange="-12 12"/>
    <motor name="joint6" joint="joint6" ctrlrange="-12 12"/>
    <motor name="joint7" joint="joint7" ctrlrange="-12 12"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 -0.785 0 -2.356 0 1.571 0.785"/>
  </keyframe>
</mujoco>
