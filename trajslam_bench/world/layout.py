"""Seeded layout sampling: random walls, obstacles, landmarks and start poses.

Every object is rejection-sampled against what is already placed (a keep-out distance),
with a bounded number of tries and a :class:`LayoutError` naming what did not fit. All
randomness comes from one ``numpy.random.Generator`` so one seed gives one arena.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from trajslam_bench.geometry import ray_cast_segments, segment_distance
from trajslam_bench.world.arena import WALL_THICKNESS, Arena, Box

__all__ = [
    "LayoutError", "rectangle", "boundary_walls", "sample_walls", "sample_obstacles",
    "sample_points", "sample_start_pose", "START_CLEARANCE", "START_HEADING_CLEARANCE",
]

START_CLEARANCE = 0.15
"""Minimum distance (m) from a random start position to any box."""
START_HEADING_CLEARANCE = 0.35
"""A random start heading must see at least this much free space ahead (m)."""


class LayoutError(RuntimeError):
    """No layout satisfying the scenario's constraints was found within the tries allowed."""


def rectangle(width: float, height: float) -> np.ndarray:
    """Counter-clockwise vertices of a ``width`` x ``height`` box with its corner at the origin."""
    return np.array([[0.0, 0.0], [width, 0.0], [width, height], [0.0, height]])


def boundary_walls(boundary: np.ndarray, thickness: float = WALL_THICKNESS) -> list[Box]:
    """Thin walls along each edge of the boundary polygon, their inner faces on the edges.

    At a convex corner each wall runs on by the thickness so the two walls close the corner;
    at a reflex corner (a non-convex polygon) they already overlap there, and running on
    would push a wall's end into the room.
    """
    boxes = []
    pts = np.asarray(boundary, float)
    edges = np.roll(pts, -1, axis=0) - pts
    incoming = np.roll(edges, 1, axis=0)
    # counter-clockwise polygon: a left turn at vertex i is a convex corner
    convex = incoming[:, 0] * edges[:, 1] - incoming[:, 1] * edges[:, 0] > 0
    for i, (a, b) in enumerate(zip(pts, np.roll(pts, -1, axis=0), strict=False)):
        d = (b - a) / np.linalg.norm(b - a)
        outward = np.array([d[1], -d[0]]) * thickness / 2  # counter-clockwise polygon: right is out
        start = a - d * thickness * convex[i]
        end = b + d * thickness * convex[(i + 1) % len(pts)]
        boxes.append(Box.wall_between(start + outward, end + outward, thickness, kind="boundary"))
    return boxes


def _boxes_apart(box: Box, others: list[Box], gap: float) -> bool:
    """Whether ``box`` keeps ``gap`` from every box in ``others`` (exact, for convex boxes)."""
    if not others:
        return True
    edges = _edges(box)
    other_edges = np.concatenate([_edges(o) for o in others])
    if np.min(segment_distance(edges, other_edges)) < gap:
        return False
    # far-apart edges can still mean one box inside the other: test one corner each way
    return not (_inside_any(box.corners()[0], others) or _inside_any_box(box, [o.corners()[0] for o in others]))


@lru_cache(maxsize=4096)
def _edges(box: Box) -> np.ndarray:
    c = box.corners()
    return np.stack([c, np.roll(c, -1, axis=0)], axis=1)


def _inside_any(point: np.ndarray, boxes: list[Box]) -> bool:
    centers = np.array([b.center for b in boxes])
    halves = np.array([b.half_size for b in boxes])
    yaws = np.array([b.yaw for b in boxes])
    d = point - centers
    c, s = np.cos(yaws), np.sin(yaws)
    local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)
    return bool(np.any(np.all(np.abs(local) <= halves, axis=1)))


def _inside_any_box(box: Box, points: list[np.ndarray]) -> bool:
    return bool(np.any(box.distance(np.array(points)) == 0.0))


def _inside(arena_boundary: np.ndarray, points: np.ndarray, margin: float) -> bool:
    lo, hi = arena_boundary.min(axis=0) + margin, arena_boundary.max(axis=0) - margin
    return bool(np.all((points >= lo) & (points <= hi)))


def _sample_boxes(rng: np.random.Generator, boundary: np.ndarray, placed: list[Box], count: int, draw, *,
                  gap: float, margin: float, max_tries: int, what: str) -> list[Box]:
    """Rejection-sample ``count`` boxes ``draw(rng, centre)``, ``gap`` apart from everything."""
    boxes: list[Box] = []
    lo, hi = boundary.min(axis=0), boundary.max(axis=0)
    for _ in range(max_tries):
        if len(boxes) == count:
            return boxes
        box = draw(rng, rng.uniform(lo, hi))
        if _inside(boundary, box.corners(), margin) and _boxes_apart(box, placed + boxes, gap):
            boxes.append(box)
    if len(boxes) == count:
        return boxes
    raise LayoutError(f"could place only {len(boxes)} of {count} {what} in {max_tries} tries")


def sample_walls(rng: np.random.Generator, boundary: np.ndarray, placed: list[Box], count: int, *,
                 length: tuple[float, float] = (0.3, 0.9), gap: float = 0.18, margin: float = 0.15,
                 max_tries: int = 5000) -> list[Box]:
    """``count`` thin walls of random length and orientation, ``gap`` apart from everything."""
    def draw(rng, c):
        half = rng.uniform(*length) / 2
        yaw = rng.uniform(0.0, np.pi)
        return Box("wall", (float(c[0]), float(c[1])), (float(half), WALL_THICKNESS / 2), float(yaw))

    return _sample_boxes(rng, boundary, placed, count, draw, gap=gap, margin=margin, max_tries=max_tries, what="walls")


def sample_obstacles(rng: np.random.Generator, boundary: np.ndarray, placed: list[Box], count: int, *,
                     size: tuple[float, float] = (0.1, 0.3), gap: float = 0.18, margin: float = 0.15,
                     max_tries: int = 5000) -> list[Box]:
    """``count`` box obstacles with random side lengths in ``size`` and random yaw."""
    def draw(rng, c):
        hx, hy = rng.uniform(*size, size=2) / 2
        return Box("obstacle", (float(c[0]), float(c[1])), (float(hx), float(hy)), float(rng.uniform(0, np.pi / 2)))

    return _sample_boxes(rng, boundary, placed, count, draw, gap=gap, margin=margin, max_tries=max_tries,
                         what="obstacles")


def sample_points(rng: np.random.Generator, boundary: np.ndarray, boxes: list[Box], count: int, *,
                  separation: float = 0.25, clearance: float = 0.05, margin: float = 0.1,
                  avoid: np.ndarray | None = None, max_tries: int = 20000) -> np.ndarray:
    """``count`` free points ``separation`` apart, ``clearance`` from every box.

    ``avoid`` holds extra points (for instance box landmarks) to keep ``separation`` from.
    """
    lo, hi = boundary.min(axis=0) + margin, boundary.max(axis=0) - margin
    pts: list[np.ndarray] = []
    others = np.zeros((0, 2)) if avoid is None else np.asarray(avoid, float).reshape(-1, 2)
    for _ in range(max_tries):
        if len(pts) == count:
            return np.array(pts).reshape(-1, 2)
        p = rng.uniform(lo, hi)
        if boxes and min(b.distance(p) for b in boxes) < clearance:
            continue
        near = np.concatenate([others, np.array(pts).reshape(-1, 2)])
        if len(near) and np.min(np.linalg.norm(near - p, axis=1)) < separation:
            continue
        pts.append(p)
    raise LayoutError(f"could place only {len(pts)} of {count} landmarks {separation} m apart in {max_tries} tries")


def sample_start_pose(rng: np.random.Generator, arena: Arena, *, clearance: float = START_CLEARANCE,
                      heading_clearance: float = START_HEADING_CLEARANCE, cone: float = np.radians(30),
                      max_tries: int = 2000) -> np.ndarray:
    """A collision-free start pose that does not face a nearby wall (thesis 5.1.2).

    The position keeps ``clearance`` from every box and lies inside the boundary; the
    heading is drawn among the directions whose whole ``cone`` sees at least
    ``heading_clearance`` of free space.
    """
    lo, hi = arena.boundary.min(axis=0), arena.boundary.max(axis=0)
    segments = arena.segments()
    fan = np.linspace(-cone, cone, 7)
    headings = np.linspace(-np.pi, np.pi, 72, endpoint=False)
    for _ in range(max_tries):
        p = rng.uniform(lo + clearance, hi - clearance)
        if not arena.contains(p) or arena.clearance(p) < clearance:
            continue
        free = ray_cast_segments(p, headings, segments, heading_clearance + 1.0) >= heading_clearance
        # a heading is valid when every ray of its cone is free
        n = len(headings)
        steps = np.round(fan / (2 * np.pi / n)).astype(int)
        valid = np.all([np.roll(free, -k) for k in steps], axis=0)
        if valid.any():
            theta = float(rng.choice(headings[valid]) + rng.uniform(-np.pi / n, np.pi / n))
            return np.array([p[0], p[1], theta])
    raise LayoutError(f"arena {arena.name!r}: no collision-free start pose facing open space in {max_tries} tries")
