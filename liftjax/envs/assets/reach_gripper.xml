<!-- FetchReach end effector alone: a body on three slide joints pulled by a mocap target
     through a `connect` equality constraint (Fetch's weld, position rows only).
     The gripper site starts at Fetch's initial grip position (1.3418, 0.7491, 0.5347) m.
     Mass, damping and solref are tuned so that a held unit action moves the site 0.030 m in
     the first 0.04 s control step and 0.033 m per step after, as FetchReachDense-v4 does. -->
<mujoco model="fetch_reach_gripper">
  <compiler angle="radian"/>
  <option timestep="0.002" gravity="0 0 0" iterations="4" ls_iterations="8">
    <flag contact="disable" warmstart="disable"/>
  </option>
  <worldbody>
    <body name="gripper" pos="1.3418 0.7491 0.5347">
      <joint name="slide_x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="slide_y" type="slide" axis="0 1 0" damping="0"/>
      <joint name="slide_z" type="slide" axis="0 0 1" damping="0"/>
      <geom name="palm" type="box" size="0.03 0.03 0.02" mass="1" rgba="0.8 0.8 0.8 1"/>
      <site name="grip" pos="0 0 0" size="0.01" rgba="1 0 0 1"/>
    </body>
    <body name="mocap" mocap="true" pos="1.3418 0.7491 0.5347">
      <geom type="sphere" size="0.005" contype="0" conaffinity="0" rgba="0 0 1 0.3" mass="0"/>
    </body>
    <site name="target" pos="1.3418 0.7491 0.5347" size="0.02" rgba="0 1 0 0.5"/>
  </worldbody>
  <equality>
    <connect name="grip_to_mocap" body1="mocap" body2="gripper" anchor="0 0 0" solref="0.02 1" solimp="0.9 0.95 0.001"/>
  </equality>
</mujoco>
