"""What both Gymnasium environments share: seeding, the episode they drive, rendering."""

from __future__ import annotations

from typing import Any
from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.core import RenderFrame

from trajslam_bench.envs.episode import Episode, EpisodeConfig, TickRecord
from trajslam_bench.envs.infos import text

__all__ = ["EpisodeEnv", "RENDER_MODES"]

RENDER_MODES = ("rgb_array", "rgb_array_list")
"""``rgb_array``: :meth:`EpisodeEnv.render` draws the picture of now; ``rgb_array_list``: every
control tick is drawn as it happens and ``render()`` returns the ticks' frames since the last
call (Gymnasium's convention for ``*_list`` modes)."""


class _Both:
    """Two ``Episode.on_tick`` observers in turn (a class, so an episode keeps pickling)."""

    def __init__(self, first: Callable[[TickRecord], None], second: Callable[[TickRecord], None]) -> None:
        self.first, self.second = first, second

    def __call__(self, record: TickRecord) -> None:
        self.first(record)
        self.second(record)


class EpisodeEnv(gym.Env):
    """A Gymnasium environment over one :class:`Episode`.

    Seeding follows Gymnasium: ``reset(seed=s)`` starts the episode seed ``s`` defines (arena
    and noise) and reseeds the sequence that later ``reset()`` calls follow; a first
    ``reset()`` without a seed draws one from ``np_random``.

    Rendering (``render_mode``) draws what the leaderboard's episode pictures and ``run
    --render`` draw: the true arena and pose beside the occupancy grid, the estimate with its
    95 % covariance ellipses, both paths, the planned trajectory, its goals and sensing
    location, and the LIDAR scan. ``metadata["render_fps"]`` is 10, one frame per 0.1 s
    control tick, so a video plays in real time. With ``render_mode=None`` nothing is drawn
    and nothing is kept.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}
    # the levels' spaces: a Dict of Boxes observed, a Box of actions
    observation_space: spaces.Dict
    action_space: spaces.Box

    def __init__(self, config: EpisodeConfig, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'rgb_array_list', got {render_mode!r}")
        self.config = config
        self.episode = Episode(config)
        self.render_mode = render_mode
        self._episode_count = 0
        self._video: Any = None
        self._frames: list[RenderFrame] = []
        self._last_tick: TickRecord | None = None
        if render_mode is not None:
            from trajslam_bench.render.episode_video import EpisodeVideo

            self._video = EpisodeVideo(self.episode)
            self._add_tick_observer(self._render_tick)

    def _add_tick_observer(self, observer: Callable[[TickRecord], None]) -> None:
        current = self.episode.on_tick
        self.episode.on_tick = observer if current is None else _Both(current, observer)

    @property
    def _episode_seed(self) -> int:
        seed = self.episode.world.episode_seed
        if seed is None:
            raise RuntimeError("reset() first: no episode has started")
        return seed

    def _start_episode(self, seed: int | None) -> None:
        if seed is None and self._episode_count == 0:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        self.episode.reset(seed)
        self._episode_count += 1
        if self._video is not None:
            self._video.restart()
            self._last_tick = None
            # the list mode's first frame is the start, as Gymnasium's render collections have it
            self._frames = [self._picture()] if self.render_mode == "rgb_array_list" else []

    def _reset_info(self) -> dict[str, Any]:
        """The ``info`` of ``reset()`` at both levels: the episode's seed, coverage and abort reason."""
        return {"episode_seed": int(self._episode_seed), "coverage": float(self.episode.coverage),
                "aborted": text(self.episode.aborted)}

    def _check_running(self) -> None:
        if self.episode.ekf is None or self.episode.done:
            raise RuntimeError("step() called on a finished (or never started) episode; call reset()")

    def _render_tick(self, record: TickRecord) -> None:
        self._video.track(record)
        self._last_tick = record
        if self.render_mode == "rgb_array_list":
            self._frames.append(self._video.picture(record))

    def _now(self) -> TickRecord:
        """The tick to draw now: the last one, or the start of the episode before any."""
        if self._last_tick is not None:
            return self._last_tick
        ep, ekf = self.episode, self.episode.ekf
        if ekf is None:
            raise RuntimeError("render() before reset(): there is no episode to draw")
        goals = ep.trajectory.goals if ep.trajectory is not None else None
        record = TickRecord(ep.tick, ep.n_done, 0, goals, ep.target, np.zeros(2), ep.world.pose, ekf.state,
                            ekf.covariance, ep.frame, bool(ep.collided))
        self._video.track(record)
        self._last_tick = record
        return record

    def _picture(self) -> np.ndarray:
        return self._video.picture(self._now())

    def render(self) -> RenderFrame | list[RenderFrame] | None:
        """The episode drawn (see the class docstring), RGB uint8.

        ``rgb_array``: the picture of now (the last control tick). ``rgb_array_list``: the
        frames of every tick since the last ``render()`` (or the reset), one per 0.1 s.
        ``None`` without a render mode.
        """
        if self.render_mode is None:
            return None
        if self.episode.ekf is None:
            raise RuntimeError("render() before reset(): there is no episode to draw")
        if self.render_mode == "rgb_array":
            return self._picture()
        frames, self._frames = self._frames, []
        return frames
