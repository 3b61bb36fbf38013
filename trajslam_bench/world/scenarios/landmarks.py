"""``landmarks-30`` and ``landmarks-15``: random point landmarks, no walls, random start.

The layouts of the low-level generalisation (thesis 5.2.3, 30 landmarks) and of the
high-level coverage experiment (5.2.5, 15 landmarks) in a 3 m x 3 m arena.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from trajslam_bench.world.arena import Arena
from trajslam_bench.world.layout import boundary_walls, rectangle, sample_points, sample_start_pose
from trajslam_bench.world.scenarios import register

SIZE = 3.0


def build(rng: np.random.Generator, n_landmarks: int, name: str, size: float = SIZE) -> Arena:
    """``n_landmarks`` random landmarks in a ``size`` x ``size`` m box, and a random start."""
    boundary = rectangle(size, size)
    boxes = boundary_walls(boundary)
    landmarks = sample_points(rng, boundary, boxes, n_landmarks)
    arena = Arena(name, None, boundary, boxes, landmarks, np.zeros(3))
    arena.start_pose = sample_start_pose(rng, arena)
    return arena


register("landmarks-30", partial(build, n_landmarks=30, name="landmarks-30"), version=1,
         description="30 random landmarks, random start, no walls (5.2.3)")
register("landmarks-15", partial(build, n_landmarks=15, name="landmarks-15"), version=1,
         description="15 random landmarks, random start, no walls (5.2.5)")
