<!-- A hand-authored maze-like arena, 3 m x 3 m: an S-shaped corridor between three inner
     walls, two box obstacles and a few free landmarks. It follows the conventions every user
     arena file follows (see trajslam_bench/world/user_arena.py): box geoms named boundary_*,
     wall_*, obstacle_*; sites named landmark_*, start; the boundary polygon as a numeric. -->
<mujoco model="maze">
  <custom>
    <numeric name="boundary" data="0 0  3 0  3 3  0 3"/>
  </custom>
  <worldbody>
    <geom name="boundary_0" type="box" pos="1.5 -0.01 0.05" size="1.52 0.01 0.05"/>
    <geom name="boundary_1" type="box" pos="3.01 1.5 0.05" size="0.01 1.52 0.05"/>
    <geom name="boundary_2" type="box" pos="1.5 3.01 0.05" size="1.52 0.01 0.05"/>
    <geom name="boundary_3" type="box" pos="-0.01 1.5 0.05" size="0.01 1.52 0.05"/>

    <geom name="wall_0" type="box" pos="0.8 1.0 0.05" size="1.0 0.01 0.05" euler="0 0 90"/>
    <geom name="wall_1" type="box" pos="1.6 2.0 0.05" size="1.0 0.01 0.05" euler="0 0 90"/>
    <geom name="wall_2" type="box" pos="2.4 1.0 0.05" size="1.0 0.01 0.05" euler="0 0 90"/>
    <geom name="wall_3" type="box" pos="1.2 2.45 0.05" size="0.25 0.01 0.05"/>
    <geom name="wall_4" type="box" pos="2.0 0.55 0.05" size="0.25 0.01 0.05"/>

    <geom name="obstacle_0" type="box" pos="0.4 2.4 0.05" size="0.1 0.1 0.05" euler="0 0 20"/>
    <geom name="obstacle_1" type="box" pos="2.75 2.3 0.05" size="0.08 0.12 0.05" euler="0 0 -30"/>

    <site name="landmark_0" pos="0.4 1.2 0.1"/>
    <site name="landmark_1" pos="1.2 0.5 0.1"/>
    <site name="landmark_2" pos="1.2 1.6 0.1"/>
    <site name="landmark_3" pos="2.0 2.6 0.1"/>
    <site name="landmark_4" pos="2.0 1.5 0.1"/>
    <site name="landmark_5" pos="2.7 0.6 0.1"/>
    <site name="landmark_6" pos="2.7 1.5 0.1"/>

    <site name="start" pos="0.4 0.4 0.001" euler="0 0 90"/>
  </worldbody>
</mujoco>
