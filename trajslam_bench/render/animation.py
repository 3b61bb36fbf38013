"""Episode animations: ground truth, the EKF-SLAM estimate, the trajectory and the map.

One frame of an :class:`EpisodeAnimator` has two panels at the same metric scale:

* left: the arena (ground truth: walls, obstacles, true landmarks, true path, true robot and
  its LIDAR fan) overlaid with the estimate (estimated path, estimated robot with its
  position ellipse, estimated landmarks with their ellipses and a thin line to the true
  landmark each one is matched to) and the current Bezier trajectory with its short-term
  goals and sensing location;
* right: the occupancy grid (white free, grey unknown, black occupied) with the estimated
  path and robot drawn into it.

A header carries the title and a few values (tick, trajectory, coverage, RMSE); a legend
and a 1 m scale bar run along the bottom. Drawing happens in BGR (OpenCV's order); the
frames an animator keeps, and everything it returns, are RGB ``uint8`` arrays.

Each layer is drawn by :mod:`trajslam_bench.render.layers` (whose drawing functions and
palette this module re-exports); covariance ellipses at
:data:`~trajslam_bench.render.layers.SIGMA_95`, the 95 % region.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from collections.abc import Mapping

import cv2
import numpy as np

from trajslam_bench.geometry import GridSpec
from trajslam_bench.world.arena import Arena
from trajslam_bench.world.robot import ROBOT_RADIUS
from trajslam_bench.render.layers import (
    _ARENA_COLORS,
    _FONT,
    _ONE,
    _SHIFT,
    PALETTE,
    SIGMA_95,
    _cross,
    _diamond,
    _finite_array,
    _fixed,
    _fx,
    _parse_estimate,
    _robot,
    draw_covariance_ellipse,
    draw_estimate,
    draw_grid_panel,
    draw_path,
    draw_trajectory,
)
from trajslam_bench.render.topdown import Canvas, draw_arena, draw_scan

__all__ = [
    "PALETTE",
    "SIGMA_95",
    "draw_covariance_ellipse",
    "draw_estimate",
    "draw_trajectory",
    "draw_path",
    "draw_grid_panel",
    "EpisodeAnimator",
]


# ---------------------------------------------------------------------------- animator
def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "n/a" if not np.isfinite(v) else f"{float(v):.3g}"
    return str(v)


def _text_w(s: str, scale: float, thickness: int = 1) -> int:
    return cv2.getTextSize(s, _FONT, scale, thickness)[0][0]


class EpisodeAnimator:
    """Collects the frames of one episode and writes them as a GIF, an MP4 or a PNG.

    Args:
        arena: the episode's arena (ground truth of the left panel).
        grid_spec: placement of the occupancy grids handed to :meth:`add_frame`.
        px_per_m: scale of both panels.
        fps: playback rate of the saved animation (frames per second).
        every: keep every ``every``-th call of :meth:`add_frame` (the others are not drawn).
        max_frames: memory guard. When a new frame would exceed it, every second kept frame
            is dropped and ``every`` doubles, so the animation still spans the whole episode
            at half the time resolution. ``None`` keeps everything.
        n_sigma: ellipse scale (default :data:`SIGMA_95`, the 95 % region).
        margin: world margin around the arena in each panel (m).
        robot_radius: drawn robot radius (m).

    A frame at the default scale for a 3 m x 3 m arena is 1024 x 640 px, 2 MB of RGB, so
    the default ``max_frames`` holds about 600 MB.
    """

    PAD = 10
    GAP = 14
    HEADER_H = 50
    LABEL_H = 22

    def __init__(self, arena: Arena, grid_spec: GridSpec, px_per_m: float = 150.0, fps: float = 10.0,
                 every: int = 1, max_frames: int | None = 300, n_sigma: float = SIGMA_95,
                 margin: float = 0.15, robot_radius: float = ROBOT_RADIUS) -> None:
        if not (np.isfinite(px_per_m) and px_per_m > 0):
            raise ValueError(f"px_per_m must be > 0, got {px_per_m}")
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be > 0, got {fps}")
        if int(every) != every or every < 1:
            raise ValueError(f"every must be a positive integer, got {every}")
        if max_frames is not None and (int(max_frames) != max_frames or max_frames < 2):
            raise ValueError(f"max_frames must be an integer >= 2 or None, got {max_frames}")
        if not (np.isfinite(n_sigma) and n_sigma > 0):
            raise ValueError(f"n_sigma must be > 0, got {n_sigma}")
        self.arena = arena
        self.grid_spec = grid_spec
        self.px_per_m = float(px_per_m)
        self.fps = float(fps)
        self.every = int(every)
        self.max_frames = None if max_frames is None else int(max_frames)
        self.n_sigma = float(n_sigma)
        self.margin = float(margin)
        self.robot_radius = float(robot_radius)
        self.frames: list[np.ndarray] = []
        self._calls = 0

        # The static arena is drawn once; each frame starts from a copy of it.
        base = Canvas(arena.bounds, self.px_per_m, self.margin)
        base.image[:] = PALETTE["page"]
        draw_arena(base, arena, colors=_ARENA_COLORS)
        self._base = base.image
        ph, pw = self._base.shape[:2]
        self._panel_hw = (ph, pw)
        width = 2 * self.PAD + 2 * pw + self.GAP
        self._legend = self._legend_layout(width - 2 * self.PAD)
        legend_h = self._legend[1]
        height = self.HEADER_H + self.LABEL_H + ph + 8 + legend_h + self.PAD
        # Multiples of 16 keep video encoders from rescaling (yuv420p, macro blocks).
        self.frame_shape: tuple[int, int, int] = (int(np.ceil(height / 16) * 16),
                                                  int(np.ceil(width / 16) * 16), 3)
        self._x_left = self.PAD + (self.frame_shape[1] - width) // 2
        self._x_right = self._x_left + pw + self.GAP
        self._y_panel = self.HEADER_H + self.LABEL_H

    # ------------------------------------------------------------------ bookkeeping
    @property
    def frame_count(self) -> int:
        """Number of frames kept so far."""
        return len(self.frames)

    @property
    def last_frame(self) -> np.ndarray | None:
        """The most recent kept frame (RGB uint8), or ``None``."""
        return self.frames[-1] if self.frames else None

    def clear(self) -> None:
        """Forget all frames (the arena background is kept)."""
        self.frames.clear()
        self._calls = 0

    # ------------------------------------------------------------------ frames
    def add_frame(self, *, true_pose, est_state, est_cov, grid, goals=None, goal_index: int | None = None,
                  target=None, scan: tuple | None = None, true_path=None, est_path=None, matches=None,
                  seen=None, control_points=None, title: str = "",
                  info: Mapping[str, object] | None = None) -> np.ndarray | None:
        """Draw and keep one frame (or skip it, see ``every``); returns the frame or ``None``.

        Args:
            true_pose: true robot pose ``(x, y, theta)``.
            est_state: EKF state ``(3 + 2n,)``; est_cov: its ``(3 + 2n, 3 + 2n)`` covariance.
            grid: the occupancy grid, ``grid_spec.shape`` uint8.
            goals: ``(N, 2)`` short-term goals of the current trajectory; goal_index: the goal
                being tracked; target: its sensing location (default ``goals[-1]``);
                control_points: optional ``(4, 2)`` Bezier control points.
            scan: ``(angles, ranges, max_range)`` of the LIDAR, drawn from the true pose.
            true_path, est_path: ``(T, 2)`` or ``(T, 3)`` positions so far.
            matches: ``(n,)`` true landmark id behind each estimated landmark (negative/NaN:
                unmatched); draws estimate-to-truth lines.
            seen: ids of the true landmarks observed this tick (ringed).
            title: header text; info: values shown after it (e.g. ``{"tick": 12,
                "trajectory": "2/5", "coverage": "40%", "RMSE": 0.031}``).

        Skipped calls (by ``every``) are not validated or drawn.

        Raises:
            ValueError: on malformed input (shapes, NaN poses or covariances, bad grid).
        """
        call = self._calls
        self._calls += 1
        if call % self.every:
            return None
        frame = self.render_frame(true_pose=true_pose, est_state=est_state, est_cov=est_cov, grid=grid,
                                  goals=goals, goal_index=goal_index, target=target, scan=scan,
                                  true_path=true_path, est_path=est_path, matches=matches, seen=seen,
                                  control_points=control_points, title=title, info=info)
        if self.max_frames is not None and len(self.frames) >= self.max_frames:
            # Thin to every second frame; the kept ones are the calls that are multiples
            # of the doubled stride, so later calls continue the same grid of ticks.
            self.frames = self.frames[::2]
            self.every *= 2
            if call % self.every:
                return None
        self.frames.append(frame)
        return frame

    def render_frame(self, *, true_pose, est_state, est_cov, grid, goals=None, goal_index=None,
                     target=None, scan=None, true_path=None, est_path=None, matches=None, seen=None,
                     control_points=None, title: str = "",
                     info: Mapping[str, object] | None = None) -> np.ndarray:
        """Draw one frame without keeping it (same arguments as :meth:`add_frame`); RGB uint8."""
        pose = _finite_array(true_pose, None, "true_pose").reshape(-1)
        if pose.shape != (3,):
            raise ValueError(f"true_pose must be (x, y, theta), got shape {np.shape(true_pose)}")
        x, cov, n = _parse_estimate(est_state, est_cov)
        g = np.asarray(grid)
        if g.dtype != np.uint8 or g.shape != self.grid_spec.shape:
            raise ValueError(f"grid must be uint8 of shape {self.grid_spec.shape}, got {g.dtype} {g.shape}")
        if scan is not None:
            if len(scan) != 3:
                raise ValueError("scan must be (angles, ranges, max_range)")
            angles = _finite_array(scan[0], None, "scan angles").reshape(-1)
            ranges = np.asarray(scan[1], dtype=float).reshape(-1)
            if ranges.shape != angles.shape or np.isnan(ranges).any():
                raise ValueError("scan ranges must match the angles and not be NaN")
            max_range = float(scan[2])
            if not (np.isfinite(max_range) and max_range > 0):
                raise ValueError(f"scan max_range must be finite and > 0, got {scan[2]}")
            ranges = np.minimum(ranges, max_range)  # +inf reads as no echo

        # ---- left: truth + estimate + plan
        left = Canvas(self.arena.bounds, self.px_per_m, self.margin)
        left.image = self._base.copy()
        if scan is not None:
            draw_scan(left, pose, angles, ranges, max_range, colors=_ARENA_COLORS, alpha=0.35,
                      hit_radius=max(1, int(round(0.01 * self.px_per_m))))
        if seen is not None:
            lm = self.arena.landmarks
            ids = np.asarray(seen, dtype=int).reshape(-1)
            if ((ids < 0) | (ids >= len(lm))).any():
                raise ValueError(f"seen ids must lie in [0, {len(lm)})")
            for i in ids:
                cv2.circle(left.image, _fixed(left.px_float(lm[i])), int(round(0.045 * self.px_per_m * _ONE)),
                           PALETTE["seen_ring"], 1, cv2.LINE_AA, _SHIFT)
        if true_path is not None:
            draw_path(left, true_path, PALETTE["truth"], 2)
        if est_path is not None:
            draw_path(left, est_path, PALETTE["estimate"], 2)
        if goals is not None:
            # A Bezier curve starts at its first control point (the robot when planned).
            start = None if control_points is None else np.asarray(control_points, float)[0]
            draw_trajectory(left, goals, goal_index, target, control_points=control_points, start=start)
        elif target is not None:
            _diamond(left.image, left.px_float(_finite_array(target, (2,), "target")),
                     max(4.0, 0.035 * self.px_per_m), PALETTE["trajectory"])
        _robot(left, pose, self.robot_radius, PALETTE["truth"], hollow=False)
        draw_estimate(left, x, cov, n_sigma=self.n_sigma, landmarks_true=self.arena.landmarks,
                      matches=matches, robot_radius=self.robot_radius)

        # ---- right: the map with the estimated robot
        right = draw_grid_panel(g, self.grid_spec, self.arena.bounds, self.px_per_m, self.margin)
        if est_path is not None:
            draw_path(right, est_path, PALETTE["estimate"], 2)
        if target is not None or goals is not None:
            tgt = np.asarray(goals, float)[-1] if target is None else np.asarray(target, float)
            _diamond(right.image, right.px_float(tgt), max(4.0, 0.035 * self.px_per_m), PALETTE["trajectory"])
        draw_estimate(right, x, cov, n_sigma=self.n_sigma, draw_landmarks=False,
                      robot_radius=self.robot_radius)

        # ---- compose
        out = np.empty(self.frame_shape, np.uint8)
        out[...] = np.array(PALETTE["page"], np.uint8)
        ph, pw = self._panel_hw
        y0 = self._y_panel
        out[y0:y0 + ph, self._x_left:self._x_left + pw] = left.image
        out[y0:y0 + ph, self._x_right:self._x_right + pw] = right.image
        for x0 in (self._x_left, self._x_right):
            cv2.rectangle(out, (x0 - 1, y0 - 1), (x0 + pw, y0 + ph), PALETTE["text_dim"], 1)
        self._header(out, title, info)
        lbl_y = y0 - 7
        cv2.putText(out, "ground truth + estimate + plan", (self._x_left, lbl_y), _FONT, 0.5,
                    PALETTE["text"], 1, cv2.LINE_AA)
        cv2.putText(out, "occupancy grid + estimated pose", (self._x_right, lbl_y), _FONT, 0.5,
                    PALETTE["text"], 1, cv2.LINE_AA)
        self._draw_legend(out, y0 + ph + 8)
        return cv2.cvtColor(out, cv2.COLOR_BGR2RGB)

    # ------------------------------------------------------------------ decorations
    def _header(self, out: np.ndarray, title: str, info: Mapping[str, object] | None) -> None:
        x0 = self._x_left
        cv2.putText(out, title or self.arena.name, (x0, 22), _FONT, 0.62, PALETTE["text"], 2, cv2.LINE_AA)
        if info:
            parts = [f"{k} {_fmt(v)}" for k, v in info.items()]
            cv2.putText(out, "   |   ".join(parts), (x0, 43), _FONT, 0.5, PALETTE["text"], 1, cv2.LINE_AA)

    def _legend_items(self) -> list[tuple[str, str]]:
        ell = "95%" if abs(self.n_sigma - SIGMA_95) < 1e-9 else f"{self.n_sigma:g}-sigma"
        return [
            ("truth_robot", "true pose / path"),
            ("est_robot", f"estimated pose / path ({ell} ellipse)"),
            ("truth_lm", "true landmark"),
            ("est_lm", f"estimated landmark ({ell})"),
            ("ray", "LIDAR"),
            ("goals", "trajectory goals (current ringed)"),
            ("target", "sensing location"),
            ("map", "map: free / unknown / occupied"),
        ]

    def _legend_layout(self, width: int) -> tuple[list[list[tuple[str, str, int]]], int]:
        # Flow layout: items wrap onto new rows so narrow arenas keep a readable legend.
        scale_w = self.px_per_m + 40
        rows: list[list[tuple[str, str, int]]] = [[]]
        used = scale_w
        for key, label in self._legend_items():
            sw = 38 if key == "map" else 22
            w = sw + 6 + _text_w(label, 0.42) + 18
            if rows[-1] and used + w > width:
                rows.append([])
                used = 0
            rows[-1].append((key, label, w))
            used += w
        return rows, 22 * len(rows) + 4

    def _draw_legend(self, out: np.ndarray, y_top: int) -> None:
        rows, _ = self._legend
        x0 = self._x_left
        # 1 m scale bar, the same for both panels.
        yb = y_top + 12
        L = int(round(self.px_per_m))
        cv2.line(out, (x0, yb), (x0 + L, yb), PALETTE["text"], 2, cv2.LINE_AA)
        for xe in (x0, x0 + L):
            cv2.line(out, (xe, yb - 4), (xe, yb + 4), PALETTE["text"], 2, cv2.LINE_AA)
        cv2.putText(out, "1 m", (x0 + L + 6, yb + 5), _FONT, 0.42, PALETTE["text"], 1, cv2.LINE_AA)
        r_px = self.robot_radius * self.px_per_m
        for r, row in enumerate(rows):
            x = x0 + (L + 40 if r == 0 else 0)
            yc = y_top + 12 + 22 * r
            for key, label, w in row:
                self._glyph(out, key, x, yc, r_px)
                sw = 38 if key == "map" else 22
                cv2.putText(out, label, (x + sw + 6, yc + 5), _FONT, 0.42, PALETTE["text"], 1, cv2.LINE_AA)
                x += w

    def _glyph(self, out: np.ndarray, key: str, x: int, yc: int, r_px: float) -> None:
        c = (x + 11, yc)
        r = min(r_px, 7.0)
        if key == "truth_robot":
            cv2.circle(out, _fixed(c), int(r * _ONE), PALETTE["truth"], -1, cv2.LINE_AA, _SHIFT)
        elif key == "est_robot":
            cv2.ellipse(out, _fixed(c), (int(10 * _ONE), int(6 * _ONE)), -20, 0, 360, PALETTE["estimate"], 1,
                        cv2.LINE_AA, _SHIFT)
            cv2.circle(out, _fixed(c), int(r * 0.8 * _ONE), PALETTE["estimate"], 2, cv2.LINE_AA, _SHIFT)
        elif key == "truth_lm":
            pts = [(c[0] + rr * np.cos(a), c[1] - rr * np.sin(a)) for a, rr in
                   zip(np.pi / 2 + np.arange(10) * np.pi / 5, np.tile([5.0, 2.2], 5), strict=False)]
            cv2.fillPoly(out, [_fx(np.array(pts))], PALETTE["truth_landmark"],
                         cv2.LINE_AA, _SHIFT)
        elif key == "est_lm":
            cv2.ellipse(out, _fixed(c), (int(9 * _ONE), int(6 * _ONE)), 30, 0, 360, PALETTE["estimate_landmark"],
                        1, cv2.LINE_AA, _SHIFT)
            _cross(out, c, 3.5, PALETTE["estimate_landmark"], 2)
        elif key == "ray":
            cv2.line(out, (x, yc + 4), (x + 20, yc - 4), PALETTE["ray"], 2, cv2.LINE_AA)
            cv2.circle(out, (x + 20, yc - 4), 2, PALETTE["hit"], -1, cv2.LINE_AA)
        elif key == "goals":
            for i, xx in enumerate((x + 2, x + 9, x + 16)):
                cv2.circle(out, _fixed((xx, yc)), int(1.8 * _ONE),
                           PALETTE["trajectory_past"] if i == 0 else PALETTE["trajectory"], -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(out, _fixed((x + 9, yc)), int(4.5 * _ONE), PALETTE["trajectory"], 2, cv2.LINE_AA, _SHIFT)
        elif key == "target":
            _diamond(out, c, 6.0, PALETTE["trajectory"])
        elif key == "map":
            for i, name in enumerate(("map_free", "map_unknown", "map_occupied")):
                cv2.rectangle(out, (x + 13 * i, yc - 6), (x + 13 * i + 11, yc + 6), PALETTE[name], -1)
                cv2.rectangle(out, (x + 13 * i, yc - 6), (x + 13 * i + 11, yc + 6), PALETTE["text_dim"], 1)

    # ------------------------------------------------------------------ output
    def save(self, path: str | Path) -> Path:
        """Write the kept frames by the file's suffix.

        * ``.gif``: every frame, looping forever, ``1 / fps`` s per frame (imageio/Pillow);
        * ``.mp4``: H.264 at ``fps`` through imageio's ffmpeg plugin; needs the
          ``imageio-ffmpeg`` package (raises ``ImportError`` saying so when it is missing);
        * ``.png``: the last frame only.

        Raises:
            ValueError: no frames yet, or an unsupported suffix.
            ImportError: ``.mp4`` without ``imageio-ffmpeg``.
        """
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".gif", ".mp4", ".png"):
            raise ValueError(f"unsupported animation format {path.suffix!r}: use .gif, .mp4 or .png")
        if not self.frames:
            raise ValueError("no frames to save: call add_frame first")
        if suffix == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
            raise ImportError("writing .mp4 needs the 'imageio-ffmpeg' package "
                              "(pip install imageio-ffmpeg); or save the animation as .gif",
                              name="imageio_ffmpeg")
        import imageio.v2 as iio2
        import imageio.v3 as iio

        path.parent.mkdir(parents=True, exist_ok=True)
        if suffix == ".png":
            iio.imwrite(path, self.frames[-1])
        elif suffix == ".gif":
            self._save_gif(path)
        else:
            with iio2.get_writer(path, format="FFMPEG", mode="I", fps=self.fps, codec="libx264",
                                 pixelformat="yuv420p", macro_block_size=16, quality=8) as writer:
                for f in self.frames:
                    # imageio annotates get_writer with its v3 plugin type; the v2 writer it returns has append_data
                    writer.append_data(f)  # type: ignore[attr-defined]
        return path

    def _save_gif(self, path: Path) -> None:
        from PIL import Image  # Pillow comes with imageio

        # One palette for the whole episode, built from a few frames across it: colours
        # stay put from frame to frame (no flicker), and mapping onto a fixed palette is
        # several times faster than Pillow's default per-frame median-cut quantiser.
        picks = np.unique(np.linspace(0, len(self.frames) - 1, min(4, len(self.frames))).round().astype(int))
        sample = Image.fromarray(np.concatenate([self.frames[i] for i in picks], axis=0))
        palette = sample.quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
        images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in self.frames]
        # GIF durations are whole centiseconds; Pillow takes ms. loop=0 loops forever.
        # Pillow merges a frame identical to the previous one into it (longer duration).
        images[0].save(path, format="GIF", save_all=True, append_images=images[1:],
                       duration=max(20, int(round(1000.0 / self.fps))), loop=0)
