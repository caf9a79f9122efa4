<!--
  marvel's Thrower: the 7-DoF arm of Pusher with a basket-like hand that throws a ball into a
  goal box, modelling gym's Thrower-v2 task (gym/envs/mujoco/assets/thrower.xml, removed from
  gym in 0.23; derived from MuJoCo models by Roboti LLC, as redistributed by OpenAI gym under
  its MIT licence notice). Written by the marvel project with gym's parameters.

  Task: frame_skip 5 (dt = 0.05 s), Euler integrator, gravity -9.81, armature 0.75, obs 23,
  act 7 (the first four motors in [-10, 10], the last three in [-15, 15]).
  Generalized coordinates (nq = 16, nv = 15): the 7 arm joints (as in Pusher), goal_slidey,
  goal_slidex (the goal box), then ball_free (3 position + 4 quaternion; 6 velocities).
-->
<mujoco model="thrower">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.01" gravity="0 0 -9.81" iterations="20" integrator="Euler"/>

  <default>
    <joint limited="true" armature="0.75" damping="1"/>
    <geom friction=".8 .1 .1" density="300" margin="0.002" condim="1" contype="0" conaffinity="0" rgba="0.55 0.6 0.7 1"/>
    <motor ctrllimited="true"/>
    <!-- The arm is nearly massless (density 1e-4) except the base column; the hand's
         capsules are the only arm geoms with contacts. -->
    <default class="link">
      <geom density="0.0001"/>
    </default>
    <default class="hand">
      <geom density="0.0001" contype="1" conaffinity="1" rgba="0.3 0.7 0.4 1"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" diffuse=".5 .5 .5"/>
    <geom name="floor" type="plane" pos="0 0.5 -0.325" size="1 1 0.1" contype="1" conaffinity="1" rgba="0.8 0.8 0.75 1"/>

    <body name="r_shoulder_pan_link" pos="0 -0.6 0" childclass="link">
      <joint name="r_shoulder_pan_joint" type="hinge" axis="0 0 1" range="-0.4854 1.214602" damping="1.0"/>
      <geom name="sp" type="capsule" fromto="0 0 -0.4 0 0 0.2" size="0.1" density="1"/>
      <geom name="e1" type="sphere" pos="-0.06 0.05 0.2" size="0.05" rgba="0.6 0.6 0.6 1"/>
      <geom name="e2" type="sphere" pos=" 0.06 0.05 0.2" size="0.05" rgba="0.6 0.6 0.6 1"/>
      <geom name="e1p" type="sphere" pos="-0.06 0.09 0.2" size="0.03" rgba="0.1 0.1 0.1 1"/>
      <geom name="e2p" type="sphere" pos=" 0.06 0.09 0.2" size="0.03" rgba="0.1 0.1 0.1 1"/>

      <body name="r_shoulder_lift_link" pos="0.1 0 0">
        <joint name="r_shoulder_lift_joint" type="hinge" axis="0 1 0" range="-0.5236 0.7963" damping="1.0"/>
        <geom name="sl" type="capsule" fromto="0 -0.1 0 0 0.1 0" size="0.1"/>

        <body name="r_upper_arm_roll_link">
          <joint name="r_upper_arm_roll_joint" type="hinge" axis="1 0 0" range="-1.5 1.7" damping="1.0"/>
          <geom name="uar" type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"/>

          <body name="r_upper_arm_link">
            <geom name="ua" type="capsule" fromto="0 0 0 0.4 0 0" size="0.06"/>

            <body name="r_elbow_flex_link" pos="0.4 0 0">
              <joint name="r_elbow_flex_joint" type="hinge" axis="0 1 0" range="-0.7 0.7" damping="1.0"/>
              <geom name="ef" type="capsule" fromto="0 -0.02 0 0 0.02 0" size="0.06"/>

              <body name="r_forearm_roll_link">
                <joint name="r_forearm_roll_joint" type="hinge" axis="1 0 0" range="-1.5 1.5" damping="1.0"/>
                <geom name="fr" type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"/>

                <body name="r_forearm_link" axisangle="1 0 0 0.392">
                  <geom name="fa" type="capsule" fromto="0 0 0 0 0 0.291" size="0.05"/>

                  <body name="r_wrist_flex_link" pos="0 0 0.321" axisangle="0 0 1 1.57">
                    <joint name="r_wrist_flex_joint" type="hinge" axis="0 0 1" range="-1.0 1.0" damping="1.0"/>
                    <geom name="wf" type="capsule" fromto="0 -0.02 0 0 0.02 0" size="0.01"/>

                    <body name="r_wrist_roll_link" axisangle="0 1 0 -1.178" childclass="hand">
                      <joint name="r_wrist_roll_joint" type="hinge" axis="0 1 0" range="0 2.25" damping="1.0"/>
                      <geom type="capsule" fromto="0 -0.05 0 0 0.05 0" size="0.01"/>
                      <!-- Seven curved fingers, three capsules each, around the palm. -->
                      <body axisangle="0 0 1 0.392">
                        <geom type="capsule" fromto="0 0.025 0 0 0.075 0.075" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.075 0 0.075 0.15" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.15 0 0 0.225" size="0.005"/>
                      </body>
                      <body axisangle="0 0 1 1.57">
                        <geom type="capsule" fromto="0 0.025 0 0 0.075 0.075" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.075 0 0.075 0.15" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.15 0 0 0.225" size="0.005"/>
                      </body>
                      <body axisangle="0 0 1 1.178">
                        <geom type="capsule" fromto="0 0.025 0 0 0.075 0.075" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.075 0 0.075 0.15" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.15 0 0 0.225" size="0.005"/>
                      </body>
                      <body axisangle="0 0 1 0.785">
                        <geom type="capsule" fromto="0 0.025 0 0 0.075 0.075" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.075 0 0.075 0.15" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.15 0 0 0.225" size="0.005"/>
                      </body>
                      <body axisangle="0 0 1 1.96">
                        <geom type="capsule" fromto="0 0.025 0 0 0.075 0.075" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.075 0 0.075 0.15" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.15 0 0 0.225" size="0.005"/>
                      </body>
                      <body axisangle="0 0 1 2.355">
                        <geom type="capsule" fromto="0 0.025 0 0 0.075 0.075" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.075 0 0.075 0.15" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.15 0 0 0.225" size="0.005"/>
                      </body>
                      <body axisangle="0 0 1 2.74">
                        <geom type="capsule" fromto="0 0.025 0 0 0.075 0.075" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.075 0 0.075 0.15" size="0.005"/>
                        <geom type="capsule" fromto="0 0.075 0.15 0 0 0.225" size="0.005"/>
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

    <!-- The goal: an open box on the floor. -->
    <body name="goal" pos="0.575 0.5 -0.328">
      <joint name="goal_slidey" type="slide" axis="0 1 0" range="-10.3213 10.3" damping="1.0"/>
      <joint name="goal_slidex" type="slide" axis="1 0 0" range="-10.3213 10.3" damping="1.0"/>
      <geom type="box" pos="0 0 0.005" size="0.075 0.075 0.001" contype="1" conaffinity="1" density="1000" rgba="0.9 0.3 0.3 1"/>
      <geom type="box" pos="0 0.075 0.034" size="0.075 0.001 0.03" contype="1" rgba="0.9 0.3 0.3 1"/>
      <geom type="box" pos="0 -0.075 0.034" size="0.075 0.001 0.03" contype="1" rgba="0.9 0.3 0.3 1"/>
      <geom type="box" pos="0.075 0 0.034" size="0.001 0.075 0.03" contype="1" rgba="0.9 0.3 0.3 1"/>
      <geom type="box" pos="-0.076 0 0.034" size="0.001 0.075 0.03" contype="1" rgba="0.9 0.3 0.3 1"/>
      <geom type="capsule" fromto="0.073 0.073 0.0075 0.073 0.073 0.06" size="0.005" contype="1" rgba="0.9 0.3 0.3 1"/>
      <geom type="capsule" fromto="0.073 -0.073 0.0075 0.073 -0.073 0.06" size="0.005" contype="1" rgba="0.9 0.3 0.3 1"/>
      <geom type="capsule" fromto="-0.073 0.073 0.0075 -0.073 0.073 0.06" size="0.005" contype="1" rgba="0.9 0.3 0.3 1"/>
      <geom type="capsule" fromto="-0.073 -0.073 0.0075 -0.073 -0.073 0.06" size="0.005" contype="1" rgba="0.9 0.3 0.3 1"/>
    </body>

    <body name="ball" pos="0.5 -0.8 0.275">
      <joint name="ball_free" type="free" limited="false" armature="0" damping="0"/>
      <geom type="sphere" size="0.03" density="25" contype="1" conaffinity="1" rgba="1 1 1 1"/>
    </body>
  </worldbody>

  <actuator>
    <motor joint="r_shoulder_pan_joint" ctrlrange="-10 10"/>
    <motor joint="r_shoulder_lift_joint" ctrlrange="-10 10"/>
    <motor joint="r_upper_arm_roll_joint" ctrlrange="-10 10"/>
    <motor joint="r_elbow_flex_joint" ctrlrange="-10 10"/>
    <motor joint="r_forearm_roll_joint" ctrlrange="-15 15"/>
    <motor joint="r_wrist_flex_joint" ctrlrange="-15 15"/>
    <motor joint="r_wrist_roll_joint" ctrlrange="-15 15"/>
  </actuator>
</mujoco>
