<!--
  marvel's Hopper: a planar one-legged robot (torso, thigh, leg, foot), modelling gym's
  Hopper-v2/v3 task (gym/envs/mujoco/assets/hopper.xml, MuJoCo 1.31 model by Roboti LLC as
  redistributed by OpenAI gym under its MIT licence notice).

  Written by the marvel project. The physical parameters (lengths, radii, masses from geometry,
  joint ranges, armature, damping, gears, contact parameters, timestep, integrator) are gym's.
  gym writes the model in global coordinates; this file uses local coordinates with each body
  frame at its joint, which gives the same kinematics and dynamics and also loads in MuJoCo
  versions that dropped coordinate="global".

  Task: frame_skip 4 (dt = 0.008 s), obs 11 = qpos[1:] + clip(qvel, -10, 10), act 3 in [-1, 1].
  Generalized coordinates: rootx (slide x), rootz (slide z, ref 1.25 so qpos0[1] = height),
  rooty (torso pitch), thigh_joint, leg_joint, foot_joint.
-->
<mujoco model="hopper">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="0.002" integrator="RK4"/>
  <visual>
    <map znear="0.02"/>
  </visual>

  <default>
    <joint limited="true" armature="1" damping="1"/>
    <geom contype="1" conaffinity="1" condim="1" margin="0.001" solref=".02 1" solimp=".8 .8 .01"
          material="body" rgba="0.8 0.6 0.4 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="200"/>
  </default>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1=".4 .5 .6" rgb2="0 0 0" width="100" height="100"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0 0 0" rgb2="0.8 0.8 0.8" width="100" height="100"/>
    <material name="floor" texture="grid" texrepeat="60 60" reflectance="0.5" shininess="1" specular="1"/>
    <material name="body"/>
  </asset>

  <worldbody>
    <light directional="true" pos="0 0 1.3" dir="0 0 -1.3" diffuse="1 1 1" specular=".1 .1 .1" cutoff="100" exponent="1"/>
    <geom name="floor" type="plane" size="20 20 .125" condim="3" material="floor" rgba="0.8 0.9 0.8 1"/>

    <body name="torso" pos="0 0 1.25">
      <camera name="track" mode="trackcom" pos="0 -3 -0.25" xyaxes="1 0 0 0 0 1"/>
      <joint name="rootx" type="slide" axis="1 0 0" limited="false" armature="0" damping="0" stiffness="0"/>
      <joint name="rootz" type="slide" axis="0 0 1" ref="1.25" limited="false" armature="0" damping="0" stiffness="0"/>
      <joint name="rooty" type="hinge" axis="0 1 0" limited="false" armature="0" damping="0" stiffness="0"/>
      <geom name="torso_geom" type="capsule" fromto="0 0 0.2 0 0 -0.2" size="0.05" friction="0.9"/>

      <body name="thigh" pos="0 0 -0.2">
        <joint name="thigh_joint" type="hinge" axis="0 -1 0" range="-150 0"/>
        <geom name="thigh_geom" type="capsule" fromto="0 0 0 0 0 -0.45" size="0.05" friction="0.9"/>

        <body name="leg" pos="0 0 -0.45">
          <joint name="leg_joint" type="hinge" axis="0 -1 0" range="-150 0"/>
          <geom name="leg_geom" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.04" friction="0.9"/>

          <body name="foot" pos="0 0 -0.5">
            <joint name="foot_joint" type="hinge" axis="0 -1 0" range="-45 45"/>
            <geom name="foot_geom" type="capsule" fromto="-0.13 0 0 0.26 0 0" size="0.06" friction="2.0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="thigh" joint="thigh_joint"/>
    <motor name="leg" joint="leg_joint"/>
    <motor name="foot" joint="foot_joint"/>
  </actuator>
</mujoco>
