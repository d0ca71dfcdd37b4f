<!-- Pointmass in a U-shaped wall (paper A.1), drawn top-down for image observations.
     Geometry must match gym_ptp/geometry.py: arena [-4, 4]^2, walls 1.0 thick on the
     lines x = -2, x = 2 (y in [-2, 1]) and y = 1 (x in [-2, 2]), point radius 0.5.
     Flat ambient light keeps colours exact; group 2 (the goal marker) is hidden in
     observation images. Written for this project. -->
<mujoco model="pointmass_uwall">
  <statistic extent="10" center="0 0 0"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="512" offheight="512"/>
    <headlight ambient="1 1 1" diffuse="0 0 0" specular="0 0 0"/>
  </visual>
  <worldbody>
    <camera name="top" pos="0 0 10" projection="orthographic" fovy="8"/>
    <geom name="floor" type="box" pos="0 0 -0.1" size="4 4 0.1" rgba="1 1 1 1"/>
    <geom name="left_arm" type="box" pos="-2 -0.5 0.5" size="0.5 2 0.5" rgba="0 0 0 1"/>
    <geom name="right_arm" type="box" pos="2 -0.5 0.5" size="0.5 2 0.5" rgba="0 0 0 1"/>
    <geom name="bar" type="box" pos="0 1 0.5" size="2.5 0.5 0.5" rgba="0 0 0 1"/>
    <body name="point" mocap="true" pos="0 0 0.5">
      <geom name="point" type="sphere" size="0.5" rgba="0 0 1 1" contype="0" conaffinity="0"/>
    </body>
    <body name="goal" mocap="true" pos="0 0 0.4">
      <geom name="goal" type="sphere" size="0.5" rgba="0 0.8 0 0.6" group="2"
            contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
