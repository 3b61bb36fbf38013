"""Animate a running :class:`~trajslam_bench.envs.episode.Episode` tick by tick.

``EpisodeVideo(episode).on_tick`` is an ``Episode.on_tick`` observer: each tick it draws the
ground truth, the estimate with its 95 % covariance ellipses, the current Bezier curve and
its goals, and the occupancy grid, with :class:`~trajslam_bench.render.animation.EpisodeAnimator`.
The episode must be reset before the first tick (the arena and grid come from it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from trajslam_bench.render.animation import EpisodeAnimator

__all__ = ["EpisodeVideo"]


class EpisodeVideo:
    """Collects one frame per tick of an episode; :meth:`save` writes .gif, .mp4 or .png."""

    def __init__(self, episode, px_per_m: float = 150.0, fps: float = 10.0, every: int = 1,
                 last_only: bool = False) -> None:
        self.episode = episode
        self.last_only = bool(last_only)  # draw only the final frame, when saving (a .png picture)
        self._last = None
        self.px_per_m, self.fps, self.every = px_per_m, fps, every
        self.animator: EpisodeAnimator | None = None
        self._arena = None
        self.true_path: list[np.ndarray] = []
        self.est_path: list[np.ndarray] = []

    def on_tick(self, record) -> None:
        """``Episode.on_tick`` observer."""
        self.track(record)
        if self.last_only:
            self._last = record
            return
        self._draw(record)

    def track(self, record) -> None:
        """Follow one tick (the paths drawn) without drawing it; a new arena starts afresh."""
        ep = self.episode
        if self.animator is None or self._arena is not ep.arena:
            self.animator = EpisodeAnimator(ep.arena, ep.spec, px_per_m=self.px_per_m, fps=self.fps, every=self.every)
            self._arena = ep.arena
            self.true_path, self.est_path = [], []
        self.true_path.append(record.pose_true[:2])
        self.est_path.append(record.state[:2])

    def restart(self) -> None:
        """Forget the paths and frames so far (a new episode, even on the same arena)."""
        self.animator, self._arena, self._last = None, None, None
        self.true_path, self.est_path = [], []

    def picture(self, record) -> np.ndarray:
        """The frame of ``record`` (a tick :meth:`track` followed), drawn but not kept; RGB uint8."""
        return self._animator().render_frame(**self._frame_args(record))

    def _draw(self, record) -> None:
        self._animator().add_frame(**self._frame_args(record))

    def _animator(self) -> EpisodeAnimator:
        # track() creates it on the first tick of an arena
        if self.animator is None:
            raise RuntimeError("track() a tick first: there is no animation yet")
        return self.animator

    def _frame_args(self, record) -> dict:
        ep = self.episode
        frame = record.frame
        params = ep.trajectory.params if ep.trajectory is not None and ep.trajectory.kind == "bezier" else None
        n_traj = ep.config.n_trajectories
        return {
            "true_pose": record.pose_true, "est_state": record.state, "est_cov": record.covariance,
            "grid": ep.mapper.grid,
            "goals": record.goals, "goal_index": record.goal_index, "target": record.target,
            "scan": (frame.scan_angles, frame.scan_ranges, ep.config.lidar.max_range),
            "true_path": np.array(self.true_path), "est_path": np.array(self.est_path),
            "matches": np.asarray(ep.ekf.slot_ids, float), "seen": frame.landmark_ids, "control_points": params,
            "title": f"{ep.arena.name} (seed {ep.world.episode_seed})",
            "info": {"tick": record.tick, "trajectory": f"{record.trajectory_index + 1}/{n_traj}",
                  "goal": "-" if record.goals is None else f"{record.goal_index + 1}/{len(record.goals)}",
                  "coverage": f"{ep.coverage:.0f}%",
                  "collided": "yes" if ep.collided or record.collided else "no"}}

    def save(self, path: str | Path) -> Path:
        """Write the animation (``.gif``, ``.mp4``) or its last frame (``.png``)."""
        if self._last is not None:
            self._draw(self._last)
            self._last = None
        if self.animator is None:
            raise RuntimeError("no frame was drawn: run an episode with on_tick=video.on_tick first")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.animator.save(path)
        return path
