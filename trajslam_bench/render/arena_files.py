"""``trajslam-bench arena``: one arena as a standalone MJCF file and a top-down picture."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from trajslam_bench.world.scenarios import Scenario

__all__ = ["write_arena"]


def write_arena(scenario: str | Scenario, seed: int, output: str | None = None, png: str | None = None, rays: int = 120,
                resolution_deg: float = 3.0, max_range: float = 0.6) -> list[str]:
    """Write the MJCF (``output``) and/or the picture (``png``) of the arena of ``seed``; lines to print.

    ``scenario`` is a name, a file path (MJCF or ROS map) or a scenario object. Both paths are
    checked before the arena is built.

    Raises:
        OutputError: a path that cannot be written or has the wrong suffix.
        ArenaError: a bad scenario.
    """
    from trajslam_bench.io import IMAGE_SUFFIXES, atomic_write_text, check_output
    from trajslam_bench.render import arena_picture
    from trajslam_bench.world import World
    from trajslam_bench.world.sensors import LidarConfig
    from trajslam_bench.world.user_arena import MJCF_SUFFIXES

    if output is not None:
        check_output(output, "-o/--output", tuple(MJCF_SUFFIXES))
    if png is not None:
        check_output(png, "--png", IMAGE_SUFFIXES)
    lidar = LidarConfig(n_rays=rays, resolution=float(np.radians(resolution_deg)), max_range=max_range)
    world = World(scenario, lidar=lidar)
    frame = world.reset(seed=seed)
    arena = world.arena
    if arena is None:  # reset() always loads one
        raise RuntimeError("the world has no arena after reset()")
    lines = []
    if output is not None:
        atomic_write_text(output, world.xml)
        lines.append(f"wrote {output}")
    if png is not None:
        Path(png).parent.mkdir(parents=True, exist_ok=True)
        arena_picture(world).save(png)
        lines.append(f"wrote {png}")
    lines.append(f"{arena.name} v{arena.version} seed {seed}: {len(arena.obstacles)} walls/obstacles, "
                 f"{len(arena.landmarks)} landmarks, start {np.round(arena.start_pose, 3).tolist()}, "
                 f"{len(frame.landmark_ids)} landmarks in view")
    return lines
