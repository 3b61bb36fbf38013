"""``fixed-sensing``: five fixed sensing locations S1..S5 with a landmark between each pair.

The layout of the low-level hyper-parameter experiment (thesis 5.2.1, fig. 5.3): no
randomness; the robot starts at the same pose and visits S1 to S5 in order, and a landmark
sits exactly half-way between successive locations so every trajectory observes one.
"""

from __future__ import annotations

import numpy as np

from trajslam_bench.world.arena import Arena
from trajslam_bench.world.layout import boundary_walls, rectangle
from trajslam_bench.world.scenarios import register

START = np.array([0.4, 0.5, 0.0])
SENSING = np.array([[0.9, 0.8], [1.4, 0.5], [1.9, 0.8], [2.4, 0.5], [2.6, 1.0]])


def build(rng: np.random.Generator) -> Arena:
    boundary = rectangle(3.0, 1.6)
    path = np.vstack([START[:2], SENSING])
    landmarks = (path[:-1] + path[1:]) / 2
    return Arena("fixed-sensing", None, boundary, boundary_walls(boundary), landmarks, START, SENSING)


register("fixed-sensing", build, version=1, randomized=False,
         description="S1..S5 fixed sensing locations, a landmark between each pair (fig. 5.3)")
