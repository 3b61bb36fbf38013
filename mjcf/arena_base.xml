<!-- The static scene every arena starts from: options, floor, light and materials.
     Walls, obstacles and the robot are added by the arena builder. -->
<mujoco model="arena">
  <compiler angle="radian"/>
  <option timestep="0.005" integrator="implicitfast"/>
  <visual>
    <global offwidth="800" offheight="800"/>
  </visual>
  <asset>
    <material name="wall" rgba="0.25 0.3 0.4 1"/>
    <material name="obstacle" rgba="0.45 0.3 0.25 1"/>
    <material name="boundary" rgba="0.2 0.2 0.2 1"/>
    <material name="floor" rgba="0.9 0.9 0.88 1"/>
  </asset>
  <worldbody>
    <light name="top" pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" group="2" material="floor" friction="1 0.005 0.0001"/>
  </worldbody>
</mujoco>
