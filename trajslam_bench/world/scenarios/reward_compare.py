"""``reward-compare``: a loop of fixed sensing locations with landmarks on one side only.

The layout of the reward-function comparison (thesis 5.2.2, fig. 5.5): the robot starts in
the bottom-left corner and moves through eight sensing locations around the arena; each
landmark lies off to the left of the straight line between two successive locations, so a
trajectory that bends towards it lowers the filter's uncertainty.
"""

from __future__ import annotations

import numpy as np

from trajslam_bench.world.arena import Arena
from trajslam_bench.world.layout import boundary_walls, rectangle
from trajslam_bench.world.scenarios import register

START = np.array([0.4, 0.4, 0.0])
SENSING = np.array([[1.2, 0.4], [2.0, 0.4], [2.6, 0.9], [2.6, 1.7], [2.0, 2.3], [1.2, 2.3], [0.6, 1.8], [0.6, 1.0]])
OFFSET = 0.3  # metres to the left of the straight path


def build(rng: np.random.Generator) -> Arena:
    boundary = rectangle(3.0, 2.7)
    path = np.vstack([START[:2], SENSING])
    mid = (path[:-1] + path[1:]) / 2
    d = path[1:] - path[:-1]
    left = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.linalg.norm(d, axis=1, keepdims=True)
    return Arena("reward-compare", None, boundary, boundary_walls(boundary), mid + OFFSET * left, START, SENSING)


register("reward-compare", build, version=1, randomized=False,
         description="loop of 8 sensing locations, landmarks on one side of each leg (fig. 5.5)")
