<!-- FetchReach with a Fetch-like arm: torso lift (slide) and the seven revolute joints of the
     Fetch arm with the real robot's link offsets (m), capsule geoms instead of meshes, its
     gripper link welded to a mocap target as in Gymnasium-Robotics' fetch/reach.xml
     (solref 0.02 1, solimp 0.9 0.95 0.001). Base at Fetch's reset position in the world
     (0.6918, 0.7441, 0). Gravity and contacts are off; joint limits are left out (the weld
     keeps the arm in its workspace), so the only constraint rows are the weld's six. -->
<mujoco model="fetch_reach_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" gravity="0 0 0" iterations="4" ls_iterations="8">
    <flag contact="disable" warmstart="disable"/>
  </option>
  <default>
    <joint damping="5" armature="1"/>
    <geom type="capsule" density="1000" contype="0" conaffinity="0" rgba="0.9 0.9 0.9 1"/>
  </default>
  <worldbody>
    <body name="base_link" pos="0.6918 0.7441 0">
      <geom type="cylinder" size="0.25 0.18" pos="0 0 0.18" mass="70"/>
      <body name="torso_lift_link" pos="-0.0869 0 0.3774">
        <joint name="torso_lift_joint" type="slide" axis="0 0 1" damping="10000000"/>
        <geom fromto="0 0 0 0 0 0.35" size="0.1"/>
        <body name="shoulder_pan_link" pos="0.1195 0 0.3486">
          <joint name="shoulder_pan_joint" axis="0 0 1"/>
          <geom fromto="0 0 0 0.117 0 0.06" size="0.06"/>
          <body name="shoulder_lift_link" pos="0.117 0 0.06">
            <joint name="shoulder_lift_joint" axis="0 1 0"/>
            <geom fromto="0 0 0 0.219 0 0" size="0.055"/>
            <body name="upperarm_roll_link" pos="0.219 0 0">
              <joint name="upperarm_roll_joint" axis="1 0 0"/>
              <geom fromto="0 0 0 0.133 0 0" size="0.05"/>
              <body name="elbow_flex_link" pos="0.133 0 0">
                <joint name="elbow_flex_joint" axis="0 1 0"/>
                <geom fromto="0 0 0 0.197 0 0" size="0.05"/>
                <body name="forearm_roll_link" pos="0.197 0 0">
                  <joint name="forearm_roll_joint" axis="1 0 0"/>
                  <geom fromto="0 0 0 0.1245 0 0" size="0.045"/>
                  <body name="wrist_flex_link" pos="0.1245 0 0">
                    <joint name="wrist_flex_joint" axis="0 1 0"/>
                    <geom fromto="0 0 0 0.1385 0 0" size="0.04"/>
                    <body name="wrist_roll_link" pos="0.1385 0 0">
                      <joint name="wrist_roll_joint" axis="1 0 0"/>
                      <geom fromto="0 0 0 0.1 0 0" size="0.035"/>
                      <body name="gripper_link" pos="0.1664 0 0">
                        <geom type="box" size="0.03 0.06 0.02"/>
                        <site name="grip" pos="0.02 0 0" size="0.01" rgba="1 0 0 1"/>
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
    <body name="mocap" mocap="true" pos="1.3418 0.7491 0.5547" quat="0.70710678 0 0.70710678 0">
      <geom type="sphere" size="0.005" rgba="0 0 1 0.3" mass="0"/>
    </body>
    <site name="target" pos="1.3418 0.7491 0.5347" size="0.02" rgba="0 1 0 0.5"/>
  </worldbody>
  <equality>
    <weld name="grip_to_mocap" body1="mocap" body2="gripper_link" relpose="0 0 0 1 0 0 0" solref="0.02 1" solimp="0.9 0.95 0.001"/>
  </equality>
</mujoco>
