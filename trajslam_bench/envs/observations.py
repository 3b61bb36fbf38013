"""Observation spaces and builders of the two levels (thesis eq. 4.12 and 4.3.3).

Both are ``gymnasium.spaces.Dict`` of ``Box`` entries so Stable-Baselines3's
``MultiInputPolicy`` takes them as they are; the occupancy grid is a channel-first uint8
image in ``[0, 255]``, which SB3 recognises as an image and feeds to its CNN.

* ``state`` ``(3 + 2 * max_landmarks,)``: the EKF state (pose, then landmark slots),
  zero-padded; ``mask`` ``(max_landmarks,)`` is 1 where a slot holds a landmark. Landmarks
  beyond ``max_landmarks`` are left out of the observation (the filter keeps them).
* ``lidar`` ``(n_rays,)``: ranges divided by the maximum range, in ``[0, 1]``.
* low level only: ``sensing`` ``(4,)``, the current and the next sensing location (world
  frame), and ``prev_action`` ``(3,)``.
* high level only: ``grid`` ``(1, 72, 72)`` uint8, the median-blurred occupancy grid view;
  with ``grid_view="maps"`` ``(8, 72, 72)``, the map channels of
  :func:`~trajslam_bench.mapping.map_channels.map_channels` (obstacles, explored space, the
  robot and its path, at the arena's scale and at a local one); ``grid_view="world-maps"``
  the same channels with the arena scale in the world frame (the grid fills the picture).
"""

from __future__ import annotations

from typing import cast

import numpy as np
from gymnasium import spaces

from trajslam_bench.envs.config import MAP_VIEWS
from trajslam_bench.mapping.map_channels import MAP_CHANNELS, map_channels

__all__ = ["GRID_SIZE", "low_level_space", "high_level_space", "padded_state", "observation_layout",
           "observation_fingerprint", "grid_channels", "context_grid", "MAP_VIEWS"]

GRID_SIZE = 72
_BIG = 1e3  # generous finite bounds: states are metres and radians


def padded_state(state: np.ndarray, max_landmarks: int) -> tuple[np.ndarray, np.ndarray]:
    """The EKF state zero-padded to ``3 + 2 * max_landmarks`` and its landmark mask."""
    out = np.zeros(3 + 2 * max_landmarks, np.float32)
    n = min((len(state) - 3) // 2, max_landmarks)
    out[: 3 + 2 * n] = state[: 3 + 2 * n]
    mask = np.zeros(max_landmarks, np.float32)
    mask[:n] = 1.0
    return out, mask


def _common(max_landmarks: int, n_rays: int) -> dict[str, spaces.Space]:
    return {
        "state": spaces.Box(-_BIG, _BIG, (3 + 2 * max_landmarks,), np.float32),
        "mask": spaces.Box(0.0, 1.0, (max_landmarks,), np.float32),
        "lidar": spaces.Box(0.0, 1.0, (n_rays,), np.float32),
    }


def _boxes(space: spaces.Dict) -> dict[str, spaces.Box]:
    # every entry of the levels' observation spaces is a Box
    return cast("dict[str, spaces.Box]", space.spaces)


def low_level_space(max_landmarks: int, n_rays: int) -> spaces.Dict:
    """Observation space of the low-level (trajectory) policy."""
    entries = _common(max_landmarks, n_rays)
    entries["sensing"] = spaces.Box(-_BIG, _BIG, (4,), np.float32)
    entries["prev_action"] = spaces.Box(-1.0, 1.0, (3,), np.float32)
    return spaces.Dict(entries)


def grid_channels(grid_view: str) -> int:
    """Channels of the high-level ``grid`` observation for a grid view."""
    return len(MAP_CHANNELS) if grid_view in MAP_VIEWS else 1


def high_level_space(max_landmarks: int, n_rays: int, grid_size: int = GRID_SIZE,
                     grid_view: str = "egocentric") -> spaces.Dict:
    """Observation space of the high-level (sensing-location) policy."""
    entries = _common(max_landmarks, n_rays)
    entries["grid"] = spaces.Box(0, 255, (grid_channels(grid_view), grid_size, grid_size), np.uint8)
    return spaces.Dict(entries)


def context_grid(context, size: int = GRID_SIZE, grid_view: str = "maps") -> np.ndarray:
    """The ``(8, size, size)`` map channels of a :class:`~trajslam_bench.contract.DecisionContext`.

    What ``grid_view`` (one of :data:`MAP_VIEWS`) observes, built from what every agent is
    given (the estimated grid, pose and path), so an agent trained on it can play a track
    whose episodes observe another view.
    """
    grid = np.asarray(context.grid)
    return map_channels(grid, context.grid_spec, context.pose, context.path, context.robot_radius,
                        size=size, frame=MAP_VIEWS[grid_view])


def low_level_observation(episode, max_landmarks: int) -> dict[str, np.ndarray]:
    """The low-level observation of an :class:`~trajslam_bench.envs.episode.Episode` now."""
    state, mask = padded_state(episode.ekf.state, max_landmarks)
    target = episode.target if episode.target is not None else episode.location
    return {"state": state, "mask": mask, "lidar": _lidar(episode),
            "sensing": np.concatenate([episode.location, target]).astype(np.float32),
            "prev_action": np.clip(episode.prev_action, -1, 1).astype(np.float32)}


def high_level_observation(episode, max_landmarks: int) -> dict[str, np.ndarray]:
    """The high-level observation of an :class:`~trajslam_bench.envs.episode.Episode` now."""
    state, mask = padded_state(episode.ekf.state, max_landmarks)
    cfg = episode.config
    if cfg.grid_view in MAP_VIEWS:
        grid = map_channels(episode.mapper.grid, episode.spec, episode.ekf.pose,
                            episode.path, cfg.safety.robot_radius, size=GRID_SIZE, frame=MAP_VIEWS[cfg.grid_view])
    else:
        grid = episode.mapper.policy_view(episode.ekf.pose, size=GRID_SIZE, mode=cfg.grid_view)[None]
    return {"state": state, "mask": mask, "lidar": _lidar(episode), "grid": grid.astype(np.uint8)}


def _lidar(episode) -> np.ndarray:
    r = episode.config.lidar.max_range
    return np.clip(episode.frame.scan_ranges / r, 0.0, 1.0).astype(np.float32)


def observation_layout(level: str, config, high_action: str = "polar") -> dict:
    """What an agent of ``level`` observes and how its action is read, for an :class:`EpisodeConfig`.

    The spaces' keys, shapes, dtypes and bounds, plus the settings that change what the
    numbers mean (LIDAR fan, landmark slots, grid view, trajectory kind and scale, the
    sensing-location range, and a high-level action read as a goal on the map,
    :mod:`trajslam_bench.agents.map_goal`). Two configurations with the same layout can run
    each other's trained agents.
    """
    from trajslam_bench.contract import check_high_action

    if level not in ("high", "low"):
        raise ValueError(f"level must be 'high' or 'low', got {level!r}")
    if check_high_action(high_action) != "polar" and level == "low":
        raise ValueError(f"high_action {high_action!r} applies to the high level only")
    lidar = config.lidar
    space = (high_level_space(config.max_landmarks, lidar.n_rays, grid_view=config.grid_view) if level == "high"
             else low_level_space(config.max_landmarks, lidar.n_rays))
    entries = {k: {"shape": list(b.shape), "dtype": str(b.dtype), "low": float(np.min(b.low)),
                   "high": float(np.max(b.high))} for k, b in _boxes(space).items()}
    return {"level": level, "observation": entries, "action_dim": 2 if level == "high" else 3,
            "lidar": {"n_rays": int(lidar.n_rays), "resolution": round(float(lidar.resolution), 9),
                      "max_range": float(lidar.max_range)},
            "max_landmarks": int(config.max_landmarks), "grid_view": config.grid_view if level == "high" else None,
            "trajectory": config.trajectory, "action_scale": float(config.action_scale),
            "sensing": [float(config.sensing.d_min), float(config.sensing.d_max)],
            # named only where it is not the thesis's polar action: earlier layouts keep their fingerprints
            **({"high_action": high_action} if high_action != "polar" else {})}


def observation_fingerprint(level: str, config, high_action: str = "polar") -> str:
    """A short hash of :func:`observation_layout` (16 hex digits)."""
    import hashlib
    import json

    text = json.dumps(observation_layout(level, config, high_action), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
