"""The :class:`Scenario`: a named, versioned arena generator.

It lives in a module of its own, below both the registry (:mod:`.scenarios`) and the
loaders of arena files (:mod:`.user_arena`, :mod:`.ros_map`, :mod:`.polygon_map`), which
all build scenarios, so none of them imports another to get the class.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from trajslam_bench.world.arena import Arena

__all__ = ["Scenario"]


@dataclass(frozen=True)
class Scenario:
    """A named arena generator.

    Attributes:
        name: registry name, e.g. ``walls-15``.
        build: ``build(rng) -> Arena``; all randomness must come from ``rng``.
        version: bumped whenever the generator's output for a seed changes.
        randomized: whether the arena depends on the seed (fixed layouts reuse one model).
        description: one line for ``trajslam-bench scenarios``.
    """

    name: str
    build: Callable[[np.random.Generator], Arena]
    version: int = 1
    randomized: bool = True
    description: str = ""

    def make(self, seed: int | None = 0) -> Arena:
        """The arena of ``seed``: bit for bit the same on every run and machine."""
        rng = np.random.default_rng(seed)
        arena = self.build(rng)
        arena.name, arena.seed, arena.version = self.name, seed if self.randomized else None, self.version
        return arena

    @cached_property
    def layout_digest(self) -> str:
        """sha256 of the arena of seed 0 (boundary, boxes, landmarks, start, sensing
        locations): what an edited arena file changes."""
        import hashlib
        import json

        arena = self.make(0)
        plain = {"boundary": arena.boundary.tolist(), "landmarks": arena.free_landmarks.tolist(),
                 "start": arena.start_pose.tolist(), "sensing": arena.sensing_locations.tolist(),
                 "boxes": [[b.kind, *map(float, b.center), *map(float, b.half_size), float(b.yaw)]
                           for b in arena.boxes]}
        return hashlib.sha256(json.dumps(plain, sort_keys=True).encode()).hexdigest()

    @cached_property
    def has_fixed_locations(self) -> bool:
        """Whether the scenario prescribes sensing locations (read once from the arena of seed 0).

        Such scenarios are run with the high level ``fixed``: the robot visits the prescribed
        locations in order instead of a planner choosing them.
        """
        return len(self.make(0).sensing_locations) > 0
