<!--
  marvel's Reacher: a two-link planar arm reaching for a target, modelling gym's Reacher-v2
  task (gym/envs/mujoco/assets/reacher.xml, derived from MuJoCo models by Roboti LLC, as
  redistributed by OpenAI gym under its MIT licence notice). Written by the marvel project with
  gym's parameters.

  Task: frame_skip 2 (dt = 0.02 s), obs 11, act 2 in [-1, 1] (gear 200). Contacts are off.
  Generalized coordinates: joint0 (shoulder, unlimited), joint1 (elbow, [-3, 3] rad),
  target_x, target_y (the target's slides, [-0.27, 0.27] m).
-->
<mujoco model="reacher">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.01" integrator="RK4" gravity="0 0 -9.81"/>

  <default>
    <joint limited="true" armature="1" damping="1"/>
    <geom contype="0" friction="1 0.1 0.1" rgba="0.7 0.7 0 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="200"/>
  </default>

  <worldbody>
    <geom name="ground" type="plane" size="1 1 10" contype="0" conaffinity="0" rgba="0.9 0.9 0.9 1"/>
    <!-- The arena's four walls (visual only: contacts are off). -->
    <geom name="wall_south" type="capsule" fromto="-.3 -.3 .01  .3 -.3 .01" size=".02" conaffinity="0" rgba="0.9 0.4 0.6 1"/>
    <geom name="wall_east"  type="capsule" fromto=" .3 -.3 .01  .3  .3 .01" size=".02" conaffinity="0" rgba="0.9 0.4 0.6 1"/>
    <geom name="wall_north" type="capsule" fromto="-.3  .3 .01  .3  .3 .01" size=".02" conaffinity="0" rgba="0.9 0.4 0.6 1"/>
    <geom name="wall_west"  type="capsule" fromto="-.3 -.3 .01 -.3  .3 .01" size=".02" conaffinity="0" rgba="0.9 0.4 0.6 1"/>
    <geom name="root" type="cylinder" fromto="0 0 0 0 0 0.02" size=".011" contype="0" conaffinity="0" rgba="0.9 0.4 0.6 1"/>

    <body name="body0" pos="0 0 .01">
      <joint name="joint0" type="hinge" axis="0 0 1" limited="false"/>
      <geom name="link0" type="capsule" fromto="0 0 0 0.1 0 0" size=".01" rgba="0.0 0.4 0.6 1"/>
      <body name="body1" pos="0.1 0 0">
        <joint name="joint1" type="hinge" axis="0 0 1" range="-3.0 3.0"/>
        <geom name="link1" type="capsule" fromto="0 0 0 0.1 0 0" size=".01" rgba="0.0 0.4 0.6 1"/>
        <body name="fingertip" pos="0.11 0 0">
          <geom name="fingertip" type="sphere" size=".01" contype="0" rgba="0.0 0.8 0.6 1"/>
        </body>
      </body>
    </body>

    <body name="target" pos=".1 -.1 .01">
      <joint name="target_x" type="slide" axis="1 0 0" range="-.27 .27" ref=".1" armature="0" damping="0" stiffness="0"/>
      <joint name="target_y" type="slide" axis="0 1 0" range="-.27 .27" ref="-.1" armature="0" damping="0" stiffness="0"/>
      <geom name="target" type="sphere" size=".009" contype="0" conaffinity="0" rgba="0.9 0.2 0.2 1"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="shoulder" joint="joint0"/>
    <motor name="elbow" joint="joint1"/>
  </actuator>
</mujoco>
