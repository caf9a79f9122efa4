<!--
  marvel's inverted double pendulum: a cart on a rail carrying two hinged poles, modelling
  gym's InvertedDoublePendulum-v2 task (gym/envs/mujoco/assets/inverted_double_pendulum.xml,
  as redistributed by OpenAI gym under its MIT licence notice). Written by the marvel project
  with gym's parameters.

  Task: timestep 0.01, frame_skip 5 (dt = 0.05 s), RK4 integrator, obs 11, act 1 in [-1, 1]
  (gear 500). Generalized coordinates: slider (cart x, [-1, 1] m), hinge (lower pole angle),
  hinge2 (upper pole angle relative to the lower one). The site "tip" marks the upper pole's end.
-->
<mujoco model="double_pendulum">
  <compiler inertiafromgeom="true"/>
  <!-- The tiny x gravity breaks the symmetry of the upright equilibrium, as in gym. -->
  <option timestep="0.01" integrator="RK4" gravity="1e-5 0 -9.81"/>
  <size nstack="3000"/>

  <default>
    <joint damping="0.05"/>
    <geom contype="0" friction="1 0.1 0.1" rgba="0.7 0.7 0 1"/>
  </default>

  <worldbody>
    <geom name="floor" type="plane" pos="0 0 -3.0" size="40 40 40" rgba="0.8 0.9 0.8 1"/>
    <geom name="rail" type="capsule" quat="0.707 0 0.707 0" size="0.02 1" rgba="0.3 0.3 0.7 1"/>
    <body name="cart">
      <joint name="slider" type="slide" axis="1 0 0" limited="true" range="-1 1" margin="0.01"/>
      <geom name="cart" type="capsule" quat="0.707 0 0.707 0" size="0.1 0.1"/>
      <body name="pole">
        <joint name="hinge" type="hinge" axis="0 1 0"/>
        <geom name="cpole" type="capsule" fromto="0 0 0 0 0 0.6" size="0.045" rgba="0 0.7 0.7 1"/>
        <body name="pole2" pos="0 0 0.6">
          <joint name="hinge2" type="hinge" axis="0 1 0"/>
          <geom name="cpole2" type="capsule" fromto="0 0 0 0 0 0.6" size="0.045" rgba="0 0.7 0.7 1"/>
          <site name="tip" pos="0 0 .6" size="0.01"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="slide" joint="slider" ctrllimited="true" ctrlrange="-1 1" gear="500"/>
  </actuator>
</mujoco>
