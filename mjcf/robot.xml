<!-- A small differential-drive base: two velocity-driven wheels and two frictionless casters
     (priority 1 so their frictionless contact wins over the floor's friction).
     Sized for the suite's distances (LIDAR 0.6 m, safety margin 0.1 m): chassis radius 0.05 m.
     Every geom is in group 3 so the LIDAR's geomgroup mask never sees the robot itself.
     The arena builder attaches the base body at the start pose under the prefix "diffbot/". -->
<mujoco model="diffbot">
  <compiler angle="radian"/>
  <default>
    <default class="body">
      <geom group="3" contype="1" conaffinity="1" rgba="0.95 0.75 0.1 1"/>
    </default>
    <default class="wheel">
      <geom group="3" type="cylinder" size="0.02 0.005" euler="1.5707963 0 0" mass="0.03"
            friction="1.2 0.005 0.0001" condim="3" rgba="0.15 0.15 0.15 1"/>
      <joint type="hinge" axis="0 1 0" damping="0.00005" armature="0.00005"/>
    </default>
    <default class="caster">
      <geom group="3" type="sphere" size="0.01" condim="1" priority="1" friction="0 0 0" mass="0.01" rgba="0.5 0.5 0.5 1"/>
    </default>
  </default>
  <worldbody>
    <body name="base">
      <freejoint name="base"/>
      <geom name="chassis" class="body" type="cylinder" size="0.05 0.015" pos="0 0 0.035" mass="0.4"/>
      <geom name="caster_front" class="caster" pos="0.035 0 0.01"/>
      <geom name="caster_rear" class="caster" pos="-0.035 0 0.01"/>
      <site name="lidar" pos="0 0 0.06" size="0.005" group="3"/>
      <!-- Bumper: a touch sensor over the chassis side (z 0.01..0.1 m). Floor contacts lie
           below it, so it reads only contacts with walls and obstacles. -->
      <site name="bumper" type="cylinder" size="0.07 0.045" pos="0 0 0.055" group="5" rgba="1 0 0 0.1"/>
      <body name="wheel_left" pos="0 0.04 0.02">
        <joint name="wheel_left" class="wheel"/>
        <geom name="wheel_left" class="wheel"/>
      </body>
      <body name="wheel_right" pos="0 -0.04 0.02">
        <joint name="wheel_right" class="wheel"/>
        <geom name="wheel_right" class="wheel"/>
      </body>
    </body>
  </worldbody>
  <sensor>
    <touch name="bumper" site="bumper"/>
  </sensor>
  <actuator>
    <velocity name="wheel_left" joint="wheel_left" kv="0.02" ctrlrange="-25 25" forcerange="-0.03 0.03"/>
    <velocity name="wheel_right" joint="wheel_right" kv="0.02" ctrlrange="-25 25" forcerange="-0.03 0.03"/>
  </actuator>
</mujoco>
