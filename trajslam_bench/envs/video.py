"""Videos of the environments with one frame per control tick.

Gymnasium's ``RecordVideo`` keeps one frame per ``step``, and a step of these environments is
a whole trajectory (25 ticks of 0.1 s and more), so a 10-decision episode would last one
second at 10 fps. :class:`RecordTickVideo` is ``RecordVideo`` for an environment made with
``render_mode="rgb_array_list"``: it keeps every tick's frame, so at the environments'
``render_fps`` of 10 the video runs in real time (a 10-trajectory episode is 25 s or more).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.wrappers import RecordVideo

__all__ = ["RecordTickVideo"]


class RecordTickVideo(RecordVideo):
    """``gymnasium.wrappers.RecordVideo`` with one frame per control tick.

    Takes ``RecordVideo``'s arguments (``video_folder``, ``episode_trigger``, ``fps``, ...);
    the environment must render ``"rgb_array_list"``::

        env = gym.make("trajslam_bench/LowLevel-v0", render_mode="rgb_array_list")
        env = RecordTickVideo(env, "videos", episode_trigger=lambda k: k == 0)

    Drawing a tick costs about 0.1 s on one core (the two panels at 150 px/m), so a recorded
    episode steps about 25 times slower than one that is not drawn.
    """

    def __init__(self, env: gym.Env, video_folder: str, **kwargs: Any) -> None:
        if env.render_mode != "rgb_array_list":
            raise ValueError(f"RecordTickVideo needs render_mode='rgb_array_list' (one frame per tick), got "
                             f"{env.render_mode!r}; plain RecordVideo records one frame per step")
        super().__init__(env, video_folder, **kwargs)

    def _capture_frame(self) -> None:
        # RecordVideo keeps only the last frame of a list; every tick's frame is wanted here.
        # They go to the video only: keeping them for render() too would hold ~2 MB a tick.
        frames = self.env.render()
        if isinstance(frames, list):
            self.recorded_frames.extend(frames)
        else:
            super()._capture_frame()
