"""The layers of an episode frame, each drawn onto a :class:`~trajslam_bench.render.topdown.Canvas`.

Covariance ellipses, the EKF-SLAM estimate (robot and landmarks with their ellipses, matched
to the true landmarks), paths, the Bezier trajectory with its short-term goals, and the
occupancy-grid panel; plus the animation's palette. Drawing happens in BGR (OpenCV's order)
with sub-pixel positions; :class:`~trajslam_bench.render.animation.EpisodeAnimator` puts the
layers together into frames.

Covariance ellipses are drawn at :data:`SIGMA_95` by the animator: the scale at which the
ellipse of a 2-D Gaussian encloses 95 % of its mass (``sqrt(chi2_2(0.95))``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import cast

import cv2
import numpy as np

from trajslam_bench.geometry import GridSpec
from trajslam_bench.render.topdown import Canvas
from trajslam_bench.world.robot import ROBOT_RADIUS

__all__ = [
    "PALETTE",
    "SIGMA_95",
    "draw_covariance_ellipse",
    "draw_estimate",
    "draw_trajectory",
    "draw_path",
    "draw_grid_panel",
]

SIGMA_95: float = float(np.sqrt(-2.0 * np.log(0.05)))
"""Ellipse scale enclosing 95 % of a 2-D Gaussian: the chi-square (2 dof) cdf is
``1 - exp(-r^2 / 2)``, so ``r = sqrt(-2 ln 0.05) = 2.4477``."""

# BGR. Truth is drawn in greys so that the two coloured layers (estimate blue/orange,
# plan magenta) read as "what the robot believes / intends" against it.
PALETTE: dict[str, tuple[int, int, int]] = {
    "page": (255, 255, 255),
    "floor": (248, 248, 248),
    "boundary": (40, 40, 40),
    "wall": (120, 120, 120),
    "obstacle": (150, 150, 150),
    "truth": (45, 45, 45),            # true robot, true path
    "truth_landmark": (70, 70, 70),
    "seen_ring": (40, 40, 40),
    "sensing_fixed": (90, 90, 90),
    "ray": (150, 150, 235),            # LIDAR rays (blended)
    "hit": (40, 40, 200),
    "estimate": (180, 119, 31),        # robot estimate, RGB (31, 119, 180)
    "estimate_landmark": (14, 127, 255),  # RGB (255, 127, 14)
    "match": (160, 160, 160),
    "trajectory": (170, 30, 200),      # RGB (200, 30, 170)
    "trajectory_past": (222, 180, 232),
    "control": (200, 140, 215),
    "map_free": (255, 255, 255),
    "map_unknown": (200, 200, 200),
    "map_occupied": (0, 0, 0),
    "text": (30, 30, 30),
    "text_dim": (110, 110, 110),
}

# The arena drawn in the animation's greys (keys of topdown.COLORS).
_ARENA_COLORS = {
    "floor": PALETTE["floor"],
    "boundary": PALETTE["boundary"],
    "wall": PALETTE["wall"],
    "obstacle": PALETTE["obstacle"],
    "landmark": PALETTE["truth_landmark"],
    "landmark_seen": PALETTE["seen_ring"],
    "sensing": PALETTE["sensing_fixed"],
    "text": PALETTE["text_dim"],
    "ray": PALETTE["ray"],
    "hit": PALETTE["hit"],
}

_SHIFT = 4  # sub-pixel bits for cv2 drawing: positions land to 1/16 px
_ONE = 1 << _SHIFT
_FONT = cv2.FONT_HERSHEY_SIMPLEX


# ---------------------------------------------------------------------------- checks
def _finite_array(value, shape: tuple[int, ...] | None, name: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {value!r}") from exc
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or inf")
    return a


def _checked_cov2(cov, name: str = "cov") -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decomposition of a symmetric PSD 2x2 (or a stack ``(n, 2, 2)``).

    Returns eigenvalues ``(..., 2)`` ascending (clamped at 0) and eigenvectors (columns).
    """
    c = np.asarray(cov, dtype=float)
    if c.shape[-2:] != (2, 2):
        raise ValueError(f"{name} must be 2x2, got shape {c.shape}")
    if not np.isfinite(c).all():
        raise ValueError(f"{name} contains NaN or inf")
    scale = np.maximum(np.abs(c).max(axis=(-2, -1)), 1e-300)
    if (np.abs(c[..., 0, 1] - c[..., 1, 0]) > 1e-6 * scale).any():
        raise ValueError(f"{name} is not symmetric")
    c = 0.5 * (c + np.swapaxes(c, -1, -2))
    w, v = np.linalg.eigh(c)
    # Round-off may leave a PSD matrix a hair negative; a clearly negative one is a bug.
    if (w[..., 0] < -1e-9 * scale).any():
        raise ValueError(f"{name} is not positive semi-definite (eigenvalues {w.min():.3g})")
    return np.maximum(w, 0.0), v


# Far-off points (a diverged estimate) are clamped so fixed-point coordinates stay well
# inside int32; cv2 clips the drawing to the image anyway.
_LIMIT_PX = 1.0e6


def _fx(points) -> np.ndarray:
    """Float pixel positions ``(..., 2)`` as int32 cv2 fixed-point (for ``shift=_SHIFT``)."""
    return np.round(np.clip(points, -_LIMIT_PX, _LIMIT_PX) * _ONE).astype(np.int32)


def _fixed(p) -> tuple[int, int]:
    """One float pixel position as a fixed-point ``(u, v)`` tuple."""
    q = _fx(p)
    return int(q[0]), int(q[1])


# ---------------------------------------------------------------------------- drawing
def draw_covariance_ellipse(canvas: Canvas, mean, cov, n_sigma: float = 2.0,
                            color: tuple[int, int, int] = PALETTE["estimate"],
                            thickness: int = 1) -> tuple[float, float, float]:
    """Draw the ``n_sigma`` ellipse of a 2-D Gaussian ``(mean, cov)`` (metres) on ``canvas``.

    ``n_sigma = 2`` encloses 86 % of the mass; use :data:`SIGMA_95` for the 95 % region.
    The ellipse's axes are the eigenvectors of ``cov`` with semi-axes
    ``n_sigma * sqrt(eigenvalue)``. The canvas flips y, so a counter-clockwise world angle
    becomes a clockwise image angle, which is what ``cv2.ellipse`` expects.

    Returns:
        ``(semi_major_px, semi_minor_px, angle_deg)``: the semi-axes in pixels and the major
        axis' world angle (counter-clockwise from +x).

    Raises:
        ValueError: ``mean`` not 2 finite numbers, ``cov`` not a finite symmetric PSD 2x2,
            or ``n_sigma`` not > 0.
    """
    m = _finite_array(mean, (2,), "mean")
    if not (np.isfinite(n_sigma) and n_sigma > 0):
        raise ValueError(f"n_sigma must be > 0, got {n_sigma}")
    w, v = _checked_cov2(_finite_array(cov, (2, 2), "cov"))
    major = v[:, 1]
    angle = float(np.degrees(np.arctan2(major[1], major[0])))
    a = float(n_sigma * np.sqrt(w[1]) * canvas.px_per_m)
    b = float(n_sigma * np.sqrt(w[0]) * canvas.px_per_m)
    # A runaway covariance must not overflow cv2's fixed-point arithmetic; beyond a few
    # canvas diagonals the ellipse is off the picture anyway.
    cap = 4.0 * float(np.hypot(*canvas.image.shape[:2]))
    a_d, b_d = min(a, cap), min(b, cap)
    c = canvas.px_float(m)
    cv2.ellipse(canvas.image, _fixed(c), (int(round(a_d * _ONE)), int(round(b_d * _ONE))),
                -angle, 0, 360, color, thickness, cv2.LINE_AA, _SHIFT)
    return a, b, angle


def _cross(img: np.ndarray, c, r: float, color, thickness: int = 1) -> None:
    for d in ((r, r), (r, -r)):
        p0 = _fixed((c[0] - d[0], c[1] - d[1]))
        p1 = _fixed((c[0] + d[0], c[1] + d[1]))
        cv2.line(img, p0, p1, color, thickness, cv2.LINE_AA, _SHIFT)


def _diamond(img: np.ndarray, c, r: float, color, filled: bool = True, thickness: int = 1) -> None:
    pts = np.array([[c[0], c[1] - r], [c[0] + r, c[1]], [c[0], c[1] + r], [c[0] - r, c[1]]])
    pts = _fx(pts)
    if filled:
        cv2.fillPoly(img, [pts], color, cv2.LINE_AA, _SHIFT)
    else:
        cv2.polylines(img, [pts], True, color, thickness, cv2.LINE_AA, _SHIFT)


def _robot(canvas: Canvas, pose: np.ndarray, radius: float, color, hollow: bool,
           thickness: int = 2) -> None:
    c = canvas.px_float(pose[:2])
    r = radius * canvas.px_per_m
    tip = canvas.px_float(pose[:2] + 1.7 * radius * np.array([np.cos(pose[2]), np.sin(pose[2])]))
    if hollow:
        # A white under-stroke keeps the outline readable on top of the filled true robot.
        cv2.circle(canvas.image, _fixed(c), int(round(r * _ONE)), PALETTE["page"], thickness + 2,
                   cv2.LINE_AA, _SHIFT)
        cv2.circle(canvas.image, _fixed(c), int(round(r * _ONE)), color, thickness, cv2.LINE_AA, _SHIFT)
        cv2.line(canvas.image, _fixed(c), _fixed(tip), color, thickness, cv2.LINE_AA, _SHIFT)
    else:
        # Filled disc; the heading tick sticks out of it in the disc's colour and continues
        # inside it in white, so it reads on any background.
        inner = canvas.px_float(pose[:2] + 0.85 * radius * np.array([np.cos(pose[2]), np.sin(pose[2])]))
        cv2.circle(canvas.image, _fixed(c), int(round(r * _ONE)), color, -1, cv2.LINE_AA, _SHIFT)
        cv2.line(canvas.image, _fixed(c), _fixed(tip), color, thickness, cv2.LINE_AA, _SHIFT)
        cv2.line(canvas.image, _fixed(c), _fixed(inner), PALETTE["page"], 1, cv2.LINE_AA, _SHIFT)


def _parse_estimate(state, P) -> tuple[np.ndarray, np.ndarray, int]:
    if np.ndim(state) != 1:
        raise ValueError(f"state must be 1-D (3 + 2n,), got shape {np.shape(state)}")
    x = _finite_array(state, None, "state")
    if len(x) < 3 or (len(x) - 3) % 2:
        raise ValueError(f"state must have length 3 + 2n, got {len(x)}")
    cov = np.asarray(P, dtype=float)
    if cov.shape != (len(x), len(x)):
        raise ValueError(f"P must have shape {(len(x), len(x))} for a state of length {len(x)}, "
                         f"got {cov.shape}")
    if not np.isfinite(cov).all():
        raise ValueError("P contains NaN or inf")
    return x, cov, (len(x) - 3) // 2


def draw_estimate(canvas: Canvas, state, P, *, n_sigma: float = SIGMA_95,
                  landmarks_true=None, matches=None, robot_radius: float = ROBOT_RADIUS,
                  robot_color: tuple[int, int, int] = PALETTE["estimate"],
                  landmark_color: tuple[int, int, int] = PALETTE["estimate_landmark"],
                  match_color: tuple[int, int, int] = PALETTE["match"],
                  draw_robot: bool = True, draw_landmarks: bool = True) -> None:
    """Draw an EKF-SLAM estimate: the robot pose and the landmarks with their ellipses.

    Args:
        canvas: where to draw (metric frame).
        state: ``(3 + 2n,)`` ``[x, y, theta, l1x, l1y, ...]``.
        P: ``(3 + 2n, 3 + 2n)`` covariance; the position block ``P[:2, :2]`` and each
            landmark's 2x2 diagonal block give the ellipses (``n_sigma`` scale).
        landmarks_true: ``(L, 2)`` true landmarks, needed with ``matches``.
        matches: ``(n,)`` index into ``landmarks_true`` of the true landmark behind each
            estimated one; a negative or NaN entry means unmatched (no line is drawn).
        robot_radius: radius of the hollow robot disc (m).
        draw_robot, draw_landmarks: which parts to draw.

    Raises:
        ValueError: wrong shapes, NaN/inf in ``state`` or ``P``, a covariance block that is
            not symmetric PSD, or a match id outside ``landmarks_true``.
    """
    x, cov, n = _parse_estimate(state, P)
    lms = x[3:].reshape(n, 2)
    blocks = np.stack([cov[3 + 2 * i:5 + 2 * i, 3 + 2 * i:5 + 2 * i] for i in range(n)]) if n else None
    # Validate everything before touching the image: a half-drawn frame hides the error.
    _checked_cov2(cov[:2, :2], "P[:2, :2]")
    if blocks is not None:
        _checked_cov2(blocks, "a landmark block of P")
    pairs = _match_pairs(matches, n, landmarks_true)
    lt = None if landmarks_true is None else np.asarray(landmarks_true, dtype=float)

    if draw_landmarks and n and blocks is not None:  # n > 0 gives the blocks
        if lt is not None:  # there are pairs only with the true landmarks
            for i, j in pairs:
                p0, p1 = canvas.px_float(lms[i]), canvas.px_float(lt[j])
                cv2.line(canvas.image, _fixed(p0), _fixed(p1), match_color, 1, cv2.LINE_AA, _SHIFT)
        arm = max(3.0, 0.025 * canvas.px_per_m)
        for i in range(n):
            draw_covariance_ellipse(canvas, lms[i], blocks[i], n_sigma, landmark_color, 1)
            _cross(canvas.image, canvas.px_float(lms[i]), arm, landmark_color, 1)
    if draw_robot:
        draw_covariance_ellipse(canvas, x[:2], cov[:2, :2], n_sigma, robot_color, 1)
        _robot(canvas, x[:3], robot_radius, robot_color, hollow=True)


def _match_pairs(matches, n: int, landmarks_true) -> list[tuple[int, int]]:
    if matches is None:
        return []
    m = np.asarray(matches, dtype=float).reshape(-1)
    if m.shape != (n,):
        raise ValueError(f"matches must have one entry per estimated landmark ({n}), got {m.shape}")
    if landmarks_true is None:
        raise ValueError("matches need landmarks_true")
    lt = np.asarray(landmarks_true, dtype=float)
    if lt.ndim != 2 or lt.shape[1] != 2:
        raise ValueError(f"landmarks_true must have shape (L, 2), got {lt.shape}")
    ok = np.isfinite(m) & (m >= 0)
    if (m[ok] != np.round(m[ok])).any() or (m[ok] >= len(lt)).any():
        raise ValueError(f"matches must be integer ids below {len(lt)} (or negative / NaN)")
    return [(i, int(m[i])) for i in np.flatnonzero(ok).tolist() if np.isfinite(lt[int(m[i])]).all()]


def draw_path(canvas: Canvas, path, color: tuple[int, int, int], thickness: int = 1) -> None:
    """A polyline through ``(T, 2)`` (or ``(T, 3)`` poses) world points; NaN rows break it."""
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"path must have shape (T, 2) or (T, 3), got {p.shape}")
    p = p[:, :2]
    good = np.isfinite(p).all(axis=1)
    # Split into runs of finite rows so a missing sample leaves a gap, not a stray line.
    edges = np.flatnonzero(np.diff(np.concatenate([[0], good.astype(np.int8), [0]])))
    runs = [_fx(canvas.px_float(p[a:b]))
            for a, b in zip(edges[::2], edges[1::2], strict=False) if b - a >= 2]
    if runs:
        cv2.polylines(canvas.image, runs, False, color, thickness, cv2.LINE_AA, _SHIFT)


def draw_trajectory(canvas: Canvas, goals, current_index: int | None = None, target=None, *,
                    control_points=None, start=None,
                    color: tuple[int, int, int] = PALETTE["trajectory"],
                    past_color: tuple[int, int, int] = PALETTE["trajectory_past"],
                    control_color: tuple[int, int, int] = PALETTE["control"]) -> None:
    """Draw a discretised trajectory: its goals, the current goal and the sensing location.

    Args:
        goals: ``(N, 2)`` short-term goals in the order the follower visits them.
        current_index: index of the goal being tracked; goals before it are dimmed, it is
            ringed. ``None`` draws every goal as upcoming; ``N`` marks all as passed.
        target: the sensing location ``(2,)``, drawn as a diamond (default ``goals[-1]``).
        control_points: optional ``(4, 2)`` Bezier control points, drawn as small squares
            joined by the control polygon.
        start: optional ``(2,)`` start of the curve, so the polyline begins at the robot.

    Raises:
        ValueError: wrong shapes, non-finite values, or ``current_index`` outside ``[0, N]``.
    """
    g = np.asarray(goals, dtype=float)
    if g.ndim != 2 or g.shape[1] != 2 or len(g) == 0:
        raise ValueError(f"goals must have shape (N, 2) with N >= 1, got {g.shape}")
    if not np.isfinite(g).all():
        raise ValueError("goals contain NaN or inf")
    n = len(g)
    k = 0 if current_index is None else int(current_index)
    if current_index is not None and (k != current_index or not 0 <= k <= n):
        raise ValueError(f"current_index must be an integer in [0, {n}], got {current_index}")
    tgt = g[-1] if target is None else _finite_array(target, (2,), "target")
    cps = None if control_points is None else _finite_array(control_points, (4, 2), "control_points")
    st = None if start is None else _finite_array(start, (2,), "start")

    img = canvas.image
    px = canvas.px_float(g)
    if cps is not None:
        cp = canvas.px_float(cps)
        cv2.polylines(img, [_fx(cp)], False, control_color, 1,
                      cv2.LINE_AA, _SHIFT)
        h = 2.5
        for q in cp:
            cv2.rectangle(img, _fixed(q - h), _fixed(q + h), control_color, 1, cv2.LINE_AA, _SHIFT)
    line = px if st is None else np.vstack([canvas.px_float(st)[None], px])
    off = 0 if st is None else 1
    # Passed part dimmed, the rest in full colour; they share the current goal's vertex.
    split = k + off
    if split >= 1:
        cv2.polylines(img, [_fx(line[:split + 1])], False, past_color, 1,
                      cv2.LINE_AA, _SHIFT)
    if split < len(line):
        cv2.polylines(img, [_fx(line[max(split - 1, 0):])], False, color, 1,
                      cv2.LINE_AA, _SHIFT)
    r_dot = max(1.5, 0.012 * canvas.px_per_m)
    for i, q in enumerate(px):
        cv2.circle(img, _fixed(q), int(round(r_dot * _ONE)), past_color if i < k else color, -1,
                   cv2.LINE_AA, _SHIFT)
    r_d = max(4.0, 0.035 * canvas.px_per_m)
    _diamond(img, canvas.px_float(tgt), r_d + 1.5, PALETTE["page"])
    _diamond(img, canvas.px_float(tgt), r_d, color)
    if current_index is not None and k < n:
        cv2.circle(img, _fixed(px[k]), int(round(2.6 * r_dot * _ONE)), color, 2, cv2.LINE_AA, _SHIFT)


def _grid_lut(colors: Mapping[str, tuple[int, int, int]]) -> np.ndarray:
    # 256 entries so a bilinearly resampled grid (values between the three levels) blends
    # linearly between the neighbouring map colours.
    levels = np.array([0, 127, 255], float)
    stops = np.array([colors["map_occupied"], colors["map_unknown"], colors["map_free"]], float)
    lut = np.empty((256, 1, 3), np.uint8)
    for ch in range(3):
        lut[:, 0, ch] = np.round(np.interp(np.arange(256), levels, stops[:, ch]))
    return lut


def draw_grid_panel(grid, spec: GridSpec, bounds: tuple[float, float, float, float] | None = None,
                    px_per_m: float = 150.0, margin: float = 0.15,
                    colors: Mapping[str, tuple[int, int, int]] | None = None) -> Canvas:
    """The occupancy grid as a :class:`Canvas` in the same metric frame as the arena's.

    ``grid[row, col]`` has row 0 at the *bottom* of the world; the canvas puts +y up, so
    rows are flipped. Each canvas pixel samples the grid at its own world position
    (bilinear); occupied cells are then painted over with any canvas pixel they touch, so
    2 px walls survive the down-scaling to the canvas resolution. Canvas pixels beyond the
    grid read as unknown.

    Args:
        grid: ``spec.shape`` uint8 (0 occupied / 127 unknown / 255 free).
        spec: the grid's placement.
        bounds: the canvas' world bounds (use the arena's so the panels line up); default the
            grid's own extent.
        px_per_m, margin: as for :class:`Canvas`.
        colors: overrides of ``map_free`` / ``map_unknown`` / ``map_occupied`` (BGR).

    Raises:
        ValueError: a grid that is not 2-D uint8 of ``spec.shape``.
    """
    g = np.asarray(grid)
    if g.dtype != np.uint8 or g.shape != spec.shape:
        raise ValueError(f"grid must be uint8 of shape {spec.shape}, got {g.dtype} {g.shape}")
    pal = {**PALETTE, **(colors or {})}
    if bounds is None:
        bounds = (spec.x0, spec.y0, spec.x0 + spec.width * spec.resolution,
                  spec.y0 + spec.height * spec.resolution)
    canvas = Canvas(cast("tuple[float, float, float, float]", tuple(float(b) for b in bounds)), px_per_m, margin)
    h, w = canvas.image.shape[:2]
    xmin, _, _, ymax = canvas.bounds
    s = 1.0 / (px_per_m * spec.resolution)  # grid cells per canvas pixel
    # Canvas pixel (u, v) -> world (xmin - margin + u/ppm, ymax + margin - v/ppm) -> cv2
    # grid coordinates (cell centres on integers): c = (x - x0)/res - 0.5, r likewise.
    m = np.array([[s, 0.0, (xmin - margin - spec.x0) / spec.resolution - 0.5],
                  [0.0, -s, (ymax + margin - spec.y0) / spec.resolution - 0.5]])
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    # Resample the one-channel grid first and colour it afterwards: a third of the work.
    values = cv2.warpAffine(g, m, (w, h), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=127)
    canvas.image = cv2.LUT(cv2.merge([values, values, values]), _grid_lut(pal))
    occ = np.where(g == 0, np.uint8(255), np.uint8(0))
    if s > 2.0:
        # Bilinear sampling only sees a 2-cell neighbourhood; widen occupied cells so a
        # coarse canvas still lands a sample on each of them.
        k = int(np.ceil(s)) - 1
        occ = cv2.dilate(occ, np.ones((k, k), np.uint8))
    occ_px = cv2.warpAffine(occ, m, (w, h), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    canvas.image[occ_px > 0] = pal["map_occupied"]
    return canvas
