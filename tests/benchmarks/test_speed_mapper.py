"""Speed of one mapper update: the mapper's backends vs a pure-Python Bresenham reference.

Run ``python -m pytest tests/benchmarks/test_speed_mapper.py --benchmark-only``; the
``mapper-update`` group compares the mapper's three backends (the compiled kernel, one
``cv2.polylines`` call, ``cv2.line`` per ray: the same pixels) and the reference, each
drawing the same scan into an 800 x 800 grid. With ``--benchmark-disable`` every body runs once, as a correctness check.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from trajslam_bench.geometry import GridSpec
from trajslam_bench.mapping import FREE, OCCUPIED, UNKNOWN, OccupancyGridMapper

SPEC = GridSpec(0.0, 0.0, 0.005, 800, 800)
ANGLES = np.deg2rad(np.arange(-180, 180, 3.0))  # 120 rays
MAX_RANGE = 0.6
POSE = (2.0, 2.0, 0.3)


def scan() -> np.ndarray:
    """Half of the rays hit something between 0.2 and 0.6 m, the rest see nothing."""
    rng = np.random.default_rng(0)
    return np.where(rng.random(ANGLES.size) < 0.5, rng.uniform(0.2, MAX_RANGE, ANGLES.size), MAX_RANGE)


def bresenham(x0: int, y0: int, x1: int, y1: int):
    """Integer Bresenham line, all octants, end points included."""
    dx, dy = abs(x1 - x0), -abs(y1 - y0)
    sx, sy = (1 if x0 < x1 else -1), (1 if y0 < y1 else -1)
    err = dx + dy
    while True:
        yield x0, y0
        if x0 == x1 and y0 == y1:
            return
        e2 = 2 * err
        if e2 >= dy:
            err += dy
            x0 += sx
        if e2 <= dx:
            err += dx
            y0 += sy


def reference_update(grid, occupied, spec, pose, angles, ranges, max_range, eps=1e-6) -> None:
    """The same mapping rule as OccupancyGridMapper.update, one pixel at a time in Python."""
    x, y, th = pose
    res, w, h = spec.resolution, spec.width, spec.height
    c0 = math.floor((x - spec.x0) / res)
    r0 = math.floor((y - spec.y0) / res)
    for a, rng in zip(angles.tolist(), ranges.tolist()):
        d = min(rng, max_range)
        ex, ey = x + d * math.cos(th + a), y + d * math.sin(th + a)
        fc, fr = (ex - spec.x0) / res, (ey - spec.y0) / res
        for c, r in bresenham(c0, r0, math.floor(fc), math.floor(fr)):
            if 0 <= c < w and 0 <= r < h and not occupied[r, c]:
                grid[r, c] = FREE
        if rng < max_range - eps:
            bc, br = math.floor(fc - 0.5), math.floor(fr - 0.5)  # 2 x 2 block around the hit
            for r in (br, br + 1):
                for c in (bc, bc + 1):
                    if 0 <= c < w and 0 <= r < h:
                        occupied[r, c] = True
                        grid[r, c] = OCCUPIED


@pytest.mark.benchmark(group="mapper-update")
def test_update_kernel(benchmark):
    """The default: the compiled line walk (the same pixels as ``cv2.polylines``)."""
    mapper = OccupancyGridMapper(SPEC, backend="kernel")
    ranges = scan()
    benchmark(mapper.update, POSE, ANGLES, ranges, MAX_RANGE)
    reference = OccupancyGridMapper(SPEC, backend="polylines")
    reference.update(POSE, ANGLES, ranges, MAX_RANGE)
    assert np.array_equal(mapper.grid, reference.grid) and np.array_equal(mapper.occupied, reference.occupied)


@pytest.mark.benchmark(group="mapper-update")
def test_update_cv2_polylines(benchmark):
    mapper = OccupancyGridMapper(SPEC, backend="polylines")
    ranges = scan()
    benchmark(mapper.update, POSE, ANGLES, ranges, MAX_RANGE)
    assert (mapper.grid == FREE).sum() > 10_000 and mapper.occupied.sum() >= 4 * 40


@pytest.mark.benchmark(group="mapper-update")
def test_update_cv2_line_per_ray(benchmark):
    mapper = OccupancyGridMapper(SPEC, backend="lines")
    ranges = scan()
    benchmark(mapper.update, POSE, ANGLES, ranges, MAX_RANGE)
    assert (mapper.grid == FREE).sum() > 10_000


@pytest.mark.benchmark(group="mapper-update")
def test_update_python_bresenham_reference(benchmark):
    grid = np.full(SPEC.shape, UNKNOWN, np.uint8)
    occupied = np.zeros(SPEC.shape, bool)
    ranges = scan()
    benchmark(reference_update, grid, occupied, SPEC, POSE, ANGLES, ranges, MAX_RANGE)
    # Same map as the OpenCV mapper, up to diagonal tie-breaking of the line rasterisers.
    mapper = OccupancyGridMapper(SPEC)
    mapper.update(POSE, ANGLES, ranges, MAX_RANGE)
    assert np.array_equal(occupied, mapper.occupied)
    differ = np.count_nonzero(grid != mapper.grid)
    assert differ <= 0.02 * np.count_nonzero(grid == FREE)


@pytest.mark.benchmark(group="mapper-median")
def test_median_blur_3x3(benchmark):
    mapper = OccupancyGridMapper(SPEC)
    mapper.update(POSE, ANGLES, scan(), MAX_RANGE)
    out = benchmark(cv2.medianBlur, mapper.grid, 3)
    assert out.shape == SPEC.shape and out.dtype == np.uint8


@pytest.mark.benchmark(group="mapper-median")
def test_policy_view_egocentric(benchmark):
    mapper = OccupancyGridMapper(SPEC)
    mapper.update(POSE, ANGLES, scan(), MAX_RANGE)
    out = benchmark(mapper.policy_view, POSE)
    assert out.shape == (72, 72) and out.dtype == np.uint8
