"""``wall-1``, ``walls-5`` and ``walls-15``: random thin walls of random length and yaw.

``wall-1`` is the obstacle-avoidance layout of thesis 5.3 (15 landmarks and one random
wall); ``walls-15`` the randomised environment of fig. A.4 (15 walls, whose end points are
the landmarks); ``walls-5`` sits between them: five walls and 15 free landmarks. Every
wall contributes its two end points as landmarks. Starts never collide and never face a
nearby wall (5.1.2).
"""

from __future__ import annotations

from functools import partial

import numpy as np

from trajslam_bench.world.arena import Arena
from trajslam_bench.world.layout import boundary_walls, rectangle, sample_points, sample_start_pose, sample_walls
from trajslam_bench.world.scenarios import register

SIZE = 3.0


def build(rng: np.random.Generator, n_walls: int, n_landmarks: int, name: str) -> Arena:
    boundary = rectangle(SIZE, SIZE)
    boxes = boundary_walls(boundary)
    walls = sample_walls(rng, boundary, boxes, n_walls)
    corner_landmarks = np.concatenate([w.landmarks() for w in walls]) if walls else None
    free = (sample_points(rng, boundary, boxes + walls, n_landmarks, avoid=corner_landmarks) if n_landmarks
            else np.zeros((0, 2)))
    arena = Arena(name, None, boundary, boxes + walls, free, np.zeros(3))
    arena.start_pose = sample_start_pose(rng, arena)
    return arena


register("wall-1", partial(build, n_walls=1, n_landmarks=15, name="wall-1"), version=1,
         description="15 random landmarks and one random wall (5.3)")
register("walls-5", partial(build, n_walls=5, n_landmarks=15, name="walls-5"), version=1,
         description="5 random walls and 15 random landmarks")
register("walls-15", partial(build, n_walls=15, n_landmarks=0, name="walls-15"), version=1,
         description="15 random walls, landmarks at their end points (fig. A.4)")
