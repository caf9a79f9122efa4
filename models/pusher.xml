<!--
  marvel's Pusher: a 7-DoF PR2-like arm pushing a cylinder to a goal on a table, modelling
  gym's Pusher-v2 task (gym/envs/mujoco/assets/pusher.xml, model "arm3d", derived from MuJoCo
  models by Roboti LLC, as redistributed by OpenAI gym under its MIT licence notice). Written by
  the marvel project with gym's parameters.

  Task: frame_skip 5 (dt = 0.05 s), Euler integrator, no gravity, obs 23, act 7 in [-2, 2].
  Generalized coordinates (nq = 11): the 7 arm joints r_shoulder_pan, r_shoulder_lift,
  r_upper_arm_roll, r_elbow_flex, r_forearm_roll, r_wrist_flex, r_wrist_roll; then obj_slidey,
  obj_slidex (the cylinder) and goal_slidey, goal_slidex (the goal marker).
-->
<mujoco model="pusher">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.01" gravity="0 0 0" iterations="20" integrator="Euler"/>

  <default>
    <joint limited="true" armature="0.04" damping="1"/>
    <geom friction=".8 .1 .1" density="300" margin="0.002" condim="1" contype="0" conaffinity="0" rgba="0.55 0.6 0.7 1"/>
    <motor ctrllimited="true" ctrlrange="-2 2"/>
  </default>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" diffuse=".5 .5 .5"/>
    <geom name="table" type="plane" pos="0 0.5 -0.325" size="1 1 0.1" contype="1" conaffinity="1" rgba="0.8 0.8 0.75 1"/>

    <body name="r_shoulder_pan_link" pos="0 -0.6 0">
      <joint name="r_shoulder_pan_joint" type="hinge" axis="0 0 1" range="-2.2854 1.714602" damping="1.0"/>
      <geom name="sp" type="capsule" fromto="0 0 -0.4 0 0 0.2" size="0.1"/>
      <!-- The robot's "eyes". -->
      <geom name="e1" type="sphere" pos="-0.06 0.05 0.2" size="0.05" rgba="0.6 0.6 0.6 1"/>
      <geom name="e2" type="sphere" pos=" 0.06 0.05 0.2" size="0.05" rgba="0.6 0.6 0.6 1"/>
      <geom name="e1p" type="sphere" pos="-0.06 0.09 0.2" size="0.03" rgba="0.1 0.1 0.1 1"/>
      <geom name="e2p" type="sphere" pos=" 0.06 0.09 0.2" size="0.03" rgba="0.1 0.1 0.1 1"/>

      <body name="r_shoulder_lift_link" pos="0.1 0 0">
        <joint name="r_shoulder_lift_joint" type="hinge" axis="0 1 0" range="-0.5236 1.3963" damping="1.0"/>
        <geom name="sl" type="capsule" fromto="0 -0.1 0 0 0.1 0" size="0.1"/>

        <body name="r_upper_arm_roll_link">
          <joint name="r_upper_arm_roll_joint" type="hinge" axis="1 0 0" range="-1.5 1.7" damping="0.1"/>
          <geom name="uar" type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"/>

          <body name="r_upper_arm_link">
            <geom name="ua" type="capsule" fromto="0 0 0 0.4 0 0" size="0.06"/>

            <body name="r_elbow_flex_link" pos="0.4 0 0">
              <joint name="r_elbow_flex_joint" type="hinge" axis="0 1 0" range="-2.3213 0" damping="0.1"/>
              <geom name="ef" type="capsule" fromto="0 -0.02 0 0 0.02 0" size="0.06"/>

              <body name="r_forearm_roll_link">
                <joint name="r_forearm_roll_joint" type="hinge" axis="1 0 0" range="-1.5 1.5" damping=".1"/>
                <geom name="fr" type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"/>

                <body name="r_forearm_link">
                  <geom name="fa" type="capsule" fromto="0 0 0 0.291 0 0" size="0.05"/>

                  <body name="r_wrist_flex_link" pos="0.321 0 0">
                    <joint name="r_wrist_flex_joint" type="hinge" axis="0 1 0" range="-1.094 0" damping=".1"/>
                    <geom name="wf" type="capsule" fromto="0 -0.02 0 0 0.02 0" size="0.01"/>

                    <body name="r_wrist_roll_link">
                      <joint name="r_wrist_roll_joint" type="hinge" axis="1 0 0" range="-1.5 1.5" damping="0.1"/>
                      <!-- The gripper: a U of three capsules that touches the object. -->
                      <geom type="capsule" fromto="0 -0.1 0 0 0.1 0" size="0.02" contype="1" conaffinity="1"/>
                      <geom type="capsule" fromto="0 -0.1 0 0.1 -0.1 0" size="0.02" contype="1" conaffinity="1"/>
                      <geom type="capsule" fromto="0 0.1 0 0.1 0.1 0" size="0.02" contype="1" conaffinity="1"/>
                      <body name="tips_arm">
                        <geom name="tip_arml" type="sphere" pos="0.1 -0.1 0" size="0.01"/>
                        <geom name="tip_armr" type="sphere" pos="0.1 0.1 0" size="0.01"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- The object to push: a light cylinder sliding on the table. -->
    <body name="object" pos="0.45 -0.05 -0.275">
      <joint name="obj_slidey" type="slide" axis="0 1 0" range="-10.3213 10.3" damping="0.5"/>
      <joint name="obj_slidex" type="slide" axis="1 0 0" range="-10.3213 10.3" damping="0.5"/>
      <geom type="sphere" size="0.05" density="0.00001" conaffinity="0" rgba="1 1 1 0"/>
      <geom type="cylinder" size="0.05 0.05" density="0.00001" contype="1" conaffinity="0" rgba="1 1 1 1"/>
    </body>

    <!-- The goal marker (no contacts). -->
    <body name="goal" pos="0.45 -0.05 -0.3230">
      <joint name="goal_slidey" type="slide" axis="0 1 0" range="-10.3213 10.3" damping="0.5"/>
      <joint name="goal_slidex" type="slide" axis="1 0 0" range="-10.3213 10.3" damping="0.5"/>
      <geom type="cylinder" size="0.08 0.001" density="0.00001" contype="0" conaffinity="0" rgba="1 0 0 1"/>
    </body>
  </worldbody>

  <actuator>
    <motor joint="r_shoulder_pan_joint"/>
    <motor joint="r_shoulder_lift_joint"/>
    <motor joint="r_upper_arm_roll_joint"/>
    <motor joint="r_elbow_flex_joint"/>
    <motor joint="r_forearm_roll_joint"/>
    <motor joint="r_wrist_flex_joint"/>
    <motor joint="r_wrist_roll_joint"/>
  </actuator>
</mujoco>
