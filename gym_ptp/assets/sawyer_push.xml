<!--
Push and reach scene (paper A.2) around the Rethink Sawyer arm that metaworld ships.
gym_ptp.envs.sawyer_push fills ${metaworld_assets} with the absolute path of
metaworld's assets folder at load time; nothing of metaworld is copied here.
Angles are in radians (metaworld's dependency file sets the compiler so).
Collision bits: table and walls are contype 8 and touch only the puck (conaffinity 9),
so the hand never scrapes the table and the invisible walls stop only the puck.
-->
<mujoco model="sawyer_push_and_reach">
  <compiler meshdir="${metaworld_assets}/sawyer_xyz" angle="radian" autolimits="true"/>
  <option timestep="0.0025" iterations="20" ls_iterations="10"/>
  <include file="${metaworld_assets}/objects/assets/xyz_base_dependencies.xml"/>

  <visual>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.4 0.4 0.4" specular="0 0 0"/>
    <quality offsamples="0"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="flat" rgb1="0.45 0.45 0.45" width="8" height="8"/>
    <material name="table" rgba="0.62 0.62 0.60 1" specular="0" shininess="0"/>
  </asset>

  <worldbody>
    <light directional="true" castshadow="false" diffuse="0.4 0.4 0.4" specular="0 0 0"
           pos="0 0.6 2" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="2 2 0.1" pos="0 0 -0.9" rgba="0.3 0.3 0.3 1"
          contype="0" conaffinity="0"/>
    <geom name="table" type="box" size="0.7 0.4 0.027" pos="0 0.6 -0.027" material="table"
          friction="0.5 0.005 0.0001" contype="8" conaffinity="0"/>
    <!-- Invisible walls: inner faces 0.04 m (the puck radius) outside the area
         x in [-0.2, 0.2], y in [0.5, 0.7], so the puck centre stays inside it. -->
    <body name="walls" pos="0 0.6 0.05">
      <geom name="wall_left" type="box" size="0.05 0.34 0.05" pos="-0.29 0 0" group="3"
            rgba="0 0 0 0" friction="0.1 0.005 0.0001" contype="8" conaffinity="0"/>
      <geom name="wall_right" type="box" size="0.05 0.34 0.05" pos="0.29 0 0" group="3"
            rgba="0 0 0 0" friction="0.1 0.005 0.0001" contype="8" conaffinity="0"/>
      <geom name="wall_near" type="box" size="0.34 0.05 0.05" pos="0 -0.19 0" group="3"
            rgba="0 0 0 0" friction="0.1 0.005 0.0001" contype="8" conaffinity="0"/>
      <geom name="wall_far" type="box" size="0.34 0.05 0.05" pos="0 0.19 0" group="3"
            rgba="0 0 0 0" friction="0.1 0.005 0.0001" contype="8" conaffinity="0"/>
    </body>

    <include file="${metaworld_assets}/objects/assets/xyz_base.xml"/>

    <body name="puck" pos="0 0.6 0.02">
      <freejoint name="puck"/>
      <!-- Explicit inertia: metaworld's compiler takes inertia from geom groups 4-5 only. -->
      <inertial pos="0 0 0" mass="0.2" diaginertia="1.07e-4 1.07e-4 1.6e-4"/>
      <geom name="puck" type="cylinder" size="0.04 0.02" rgba="0.1 0.2 0.95 1"
            friction="0.5 0.005 0.0001" condim="3" contype="1" conaffinity="9"
            solmix="1000" solref="0.005 1" solimp="0.99 0.999 0.001"/>
    </body>

    <!-- Goal markers, drawn only in the render_mode view (group 2 is hidden in
         observation images). -->
    <body name="hand_goal" mocap="true" pos="0 0.6 0.001">
      <geom type="cylinder" size="0.02 0.001" rgba="0.1 0.9 0.1 0.6" group="2"
            contype="0" conaffinity="0"/>
    </body>
    <body name="puck_goal" mocap="true" pos="0 0.6 0.001">
      <geom type="cylinder" size="0.04 0.001" rgba="0.2 0.4 1 0.6" group="2"
            contype="0" conaffinity="0"/>
    </body>

    <!-- Fixed camera in front of the table, 0.7 m from the area centre (0, 0.6, 0.02),
         looking back at it 55 degrees down (image right is world -x). -->
    <camera name="observation" pos="0 1.0015 0.5934" xyaxes="-1 0 0 0 -0.8192 0.5736"
            fovy="45"/>
  </worldbody>

  <equality>
    <!-- The mocap body carries the hand: identity relative pose. torquescale 10
         makes the weld's rotation ten times stiffer than its translation, so the hand
         stays upright when it pushes a puck jammed against a wall (with 1 it tilted 7
         degrees and rode up onto the puck); a stiffer solref would make the
         translation fight the puck's stiff contacts and shoot it through a wall. -->
    <weld name="hand_to_mocap" body1="mocap" body2="hand" relpose="0 0 0 1 0 0 0"
          solref="0.02 1" torquescale="10"/>
  </equality>
</mujoco>
