"""What both Gymnasium environments share: seeding, the episode they drive, rendering."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from trajslam_bench.envs.episode import Episode, EpisodeConfig

__all__ = ["EpisodeEnv"]


class EpisodeEnv(gym.Env):
    """A Gymnasium environment over one :class:`Episode`.

    Seeding follows Gymnasium: ``reset(seed=s)`` starts the episode seed ``s`` defines (arena
    and noise) and reseeds the sequence that later ``reset()`` calls follow; a first
    ``reset()`` without a seed draws one from ``np_random``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: EpisodeConfig, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.config = config
        self.episode = Episode(config)
        self.render_mode = render_mode
        self._episode_count = 0

    def _start_episode(self, seed: int | None) -> None:
        if seed is None and self._episode_count == 0:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        self.episode.reset(seed)
        self._episode_count += 1

    def _check_running(self) -> None:
        if self.episode.ekf is None or self.episode.done:
            raise RuntimeError("step() called on a finished (or never started) episode; call reset()")

    def render(self) -> np.ndarray | None:
        """An RGB top-down picture of the arena, the landmarks found and the robot."""
        if self.render_mode != "rgb_array":
            return None
        from trajslam_bench.render.topdown import Canvas, draw_arena, draw_pose

        canvas = Canvas(self.episode.arena.bounds, 150)
        draw_arena(canvas, self.episode.arena, seen=np.flatnonzero(self.episode.discovered))
        draw_pose(canvas, self.episode.world.pose)
        return canvas.image[..., ::-1].copy()
