"""``maze``: a hand-authored maze-like arena, loaded from ``mjcf/maze.xml``.

It is loaded the way a user loads their own arena file (see
:mod:`trajslam_bench.world.user_arena`): the file is the scenario.
"""

from __future__ import annotations

from trajslam_bench.world.mjcf_builder import MJCF_DIR
from trajslam_bench.world.scenarios import register_mjcf

register_mjcf("maze", MJCF_DIR / "maze.xml", version=1,
              description="hand-authored maze of corridors and box obstacles (mjcf/maze.xml)")
