"""Top-down pictures of an arena and what the robot senses, drawn with OpenCV.

World coordinates are metres with +y up; the canvas flips them into image rows. Colours
are BGR (OpenCV's order); :meth:`Canvas.save` writes PNG.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Mapping

import cv2
import numpy as np

from trajslam_bench.world.arena import Arena
from trajslam_bench.world.robot import ROBOT_RADIUS

__all__ = ["Canvas", "draw_arena", "draw_scan", "draw_pose", "arena_picture", "COLORS"]

COLORS = {
    "floor": (245, 245, 242),
    "boundary": (40, 40, 40),
    "wall": (110, 80, 60),
    "obstacle": (70, 90, 140),
    "landmark": (40, 160, 40),
    "landmark_seen": (0, 200, 255),
    "ray": (90, 90, 230),
    "hit": (20, 20, 200),
    "robot": (20, 170, 240),
    "sensing": (0, 0, 0),
    "text": (30, 30, 30),
}


@dataclass
class Canvas:
    """An image with a metric frame: ``px_per_m`` pixels per metre, ``margin`` m around ``bounds``."""

    bounds: tuple[float, float, float, float]
    px_per_m: float = 200.0
    margin: float = 0.15
    image: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        xmin, ymin, xmax, ymax = self.bounds
        w = int(np.ceil((xmax - xmin + 2 * self.margin) * self.px_per_m))
        h = int(np.ceil((ymax - ymin + 2 * self.margin) * self.px_per_m))
        self.image = np.full((h, w, 3), 255, np.uint8)

    def px(self, xy) -> np.ndarray:
        """World ``(..., 2)`` points to integer pixel ``(..., 2)`` ``(u, v)`` coordinates."""
        return np.round(self.px_float(xy)).astype(np.int32)

    def px_float(self, xy) -> np.ndarray:
        """World ``(..., 2)`` points to unrounded pixel ``(..., 2)`` ``(u, v)`` coordinates.

        Pixel centres sit on integers (OpenCV's convention), so ``np.round`` of this is
        :meth:`px`; the fractional part lets sub-pixel drawing (``shift``) stay exact.
        """
        xy = np.asarray(xy, float)
        xmin, _, _, ymax = self.bounds
        u = (xy[..., 0] - xmin + self.margin) * self.px_per_m
        v = (ymax + self.margin - xy[..., 1]) * self.px_per_m
        return np.stack([u, v], axis=-1)

    def length(self, metres: float) -> int:
        """A length in metres as a whole number of pixels (at least 1)."""
        return max(1, int(round(metres * self.px_per_m)))

    def text(self, s: str, org: tuple[int, int], scale: float = 0.45, color=COLORS["text"]) -> None:
        """Anti-aliased label at pixel ``org``."""
        cv2.putText(self.image, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)

    def save(self, path: str | Path) -> Path:
        """Write the image (PNG by the file name's suffix)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(path), self.image):
            raise OSError(f"could not write {path}")
        return path


def _merged(colors: Mapping[str, tuple[int, int, int]] | None) -> dict:
    return COLORS if not colors else {**COLORS, **colors}


def _star(canvas: Canvas, center, radius_px: int, color, filled: bool = True) -> None:
    angles = np.pi / 2 + np.arange(10) * np.pi / 5
    r = np.where(np.arange(10) % 2 == 0, radius_px, radius_px * 0.45)
    c = canvas.px(center)
    pts = np.stack([c[0] + r * np.cos(angles), c[1] - r * np.sin(angles)], axis=1).round().astype(np.int32)
    if filled:
        cv2.fillPoly(canvas.image, [pts], color, cv2.LINE_AA)
    else:
        cv2.polylines(canvas.image, [pts], True, color, 1, cv2.LINE_AA)


def draw_arena(canvas: Canvas, arena: Arena, seen: np.ndarray | None = None,
               colors: Mapping[str, tuple[int, int, int]] | None = None, labels: bool = True) -> None:
    """Floor, walls, obstacles, landmarks (ringed when in ``seen``), sensing locations.

    ``colors`` overrides entries of :data:`COLORS` (BGR) by key; ``labels=False`` leaves
    out the ``S1 ..`` names of the sensing locations.
    """
    pal = _merged(colors)
    cv2.fillPoly(canvas.image, [canvas.px(arena.boundary)], pal["floor"], cv2.LINE_AA)
    for box in arena.boxes:
        cv2.fillPoly(canvas.image, [canvas.px(box.corners())], pal[box.kind], cv2.LINE_AA)
    seen_set = set(np.asarray(seen if seen is not None else [], int).tolist())
    for i, lm in enumerate(arena.landmarks):
        if i in seen_set:
            _star(canvas, lm, canvas.length(0.035), pal["landmark_seen"])
        _star(canvas, lm, canvas.length(0.025), pal["landmark"], filled=True)
    for i, s in enumerate(arena.sensing_locations):
        c = canvas.px(s)
        r = canvas.length(0.03)
        diamond = np.array([[c[0], c[1] - r], [c[0] + r, c[1]], [c[0], c[1] + r], [c[0] - r, c[1]]], np.int32)
        cv2.fillPoly(canvas.image, [diamond], pal["sensing"], cv2.LINE_AA)
        if labels:
            canvas.text(f"S{i + 1}", (int(c[0] + r + 2), int(c[1] + 4)), 0.4, pal["text"])


def draw_scan(canvas: Canvas, pose, angles, ranges, max_range: float,
              colors: Mapping[str, tuple[int, int, int]] | None = None, alpha: float = 0.45,
              hit_radius: int = 2) -> None:
    """The LIDAR fan from ``pose``: rays as translucent lines, hits as dots.

    ``colors`` overrides the ``ray`` / ``hit`` entries of :data:`COLORS`; ``alpha`` is the
    opacity of the rays.
    """
    pal = _merged(colors)
    x, y, theta = pose
    ranges = np.asarray(ranges, float)
    a = np.asarray(angles) + theta
    ends = np.stack([x + np.cos(a) * ranges, y + np.sin(a) * ranges], axis=1)
    o = canvas.px((x, y))
    ends_px = canvas.px(ends)
    # Blend only the fan's bounding box: outside it the overlay equals the image, so the
    # result is the same as blending the whole canvas, at a fraction of the cost.
    h, w = canvas.image.shape[:2]
    pts = np.vstack([ends_px, o[None]])
    u0, v0 = np.clip(pts.min(axis=0) - 2, 0, (w, h))
    u1, v1 = np.clip(pts.max(axis=0) + 3, 0, (w, h))
    if u1 > u0 and v1 > v0:
        roi = canvas.image[v0:v1, u0:u1]
        overlay = roi.copy()
        off = np.array([u0, v0])
        for end in ends_px:
            cv2.line(overlay, tuple(o - off), tuple(end - off), pal["ray"], 1, cv2.LINE_AA)
        cv2.addWeighted(overlay, alpha, roi, 1.0 - alpha, 0, roi)
    for end, r in zip(ends_px, ranges, strict=False):
        if r < max_range - 1e-6:
            cv2.circle(canvas.image, tuple(end), hit_radius, pal["hit"], -1, cv2.LINE_AA)


def draw_pose(canvas: Canvas, pose, radius: float = ROBOT_RADIUS, color=COLORS["robot"]) -> None:
    """The robot as a disc of ``radius`` with a heading tick."""
    x, y, theta = pose
    c = canvas.px((x, y))
    cv2.circle(canvas.image, tuple(c), canvas.length(radius), color, -1, cv2.LINE_AA)
    tip = canvas.px((x + 1.6 * radius * np.cos(theta), y + 1.6 * radius * np.sin(theta)))
    cv2.line(canvas.image, tuple(c), tuple(tip), (0, 0, 0), 2, cv2.LINE_AA)


def _legend(canvas: Canvas, title: str) -> None:
    canvas.text(title, (8, 16), 0.5)
    # one-metre scale bar in the bottom-left margin
    h = canvas.image.shape[0]
    x0, y0 = 10, h - 10
    cv2.line(canvas.image, (x0, y0), (x0 + canvas.length(1.0), y0), (0, 0, 0), 2)
    canvas.text("1 m", (x0 + canvas.length(1.0) + 4, y0 + 4), 0.4)


def arena_picture(world, px_per_m: float = 200.0) -> Canvas:
    """A top-down picture of a reset world: arena, start pose, LIDAR fan, landmarks in view.

    Landmarks the detector sees from the start pose are ringed; hits of the fan are dots.
    """
    arena = world.arena
    frame = world.frame
    canvas = Canvas(arena.bounds, px_per_m)
    draw_arena(canvas, arena, seen=frame.landmark_ids)
    draw_scan(canvas, frame.pose_true, frame.scan_angles, frame.scan_ranges, world.lidar_config.max_range)
    draw_pose(canvas, frame.pose_true, ROBOT_RADIUS)
    seed = "" if arena.seed is None else f"  seed {arena.seed}"
    _legend(canvas, f"{arena.name} v{arena.version}{seed}: {len(arena.landmarks)} landmarks, "
                    f"{len(frame.landmark_ids)} in view")
    return canvas
