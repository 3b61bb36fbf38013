"""Speed of the world layer (pytest-benchmark).

Run: ``python -m pytest tests/benchmarks/test_speed_world.py --benchmark-enable --benchmark-only``.
The ``scan`` group compares the suite's one-``mj_multiRay`` scan with a reference kept
here only: the Shapely LineString-per-ray LIDAR of the original 2D simulator.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon

from trajslam_bench.world import World, make_arena
from trajslam_bench.world.mjcf_builder import compile_model


def shapely_scan(origin, angles, polygons, max_range):
    """Reference LIDAR: one LineString per ray, intersected with every obstacle polygon."""
    out = np.full(len(angles), max_range)
    p = Point(origin)
    for i, a in enumerate(angles):
        ray = LineString([origin, (origin[0] + max_range * np.cos(a), origin[1] + max_range * np.sin(a))])
        for poly in polygons:
            hit = ray.intersection(poly)
            if not hit.is_empty:
                out[i] = min(out[i], p.distance(hit))
    return out


@pytest.fixture(scope="module")
def world():
    w = World("walls-15")
    w.reset(seed=12)
    for _ in range(5):
        w.step((0.1, 0.3))
    return w


def _origin(w):
    x, y, _ = w.pose
    return np.array([x, y, w.data.qpos[w._free_qpos + 2] + w._lidar_z])


def test_scan_mj_multiray(benchmark, world):
    benchmark.group = "scan (120 rays, walls-15)"
    origin, heading = _origin(world), world.pose[2]
    ranges = benchmark(world.lidar.scan, world.data, origin, heading)
    assert ranges.shape == (120,)


def test_scan_shapely_reference(benchmark, world):
    benchmark.group = "scan (120 rays, walls-15)"
    polygons = [Polygon(b.corners()) for b in world.arena.boxes]
    origin, heading = _origin(world), world.pose[2]
    angles = world.lidar.angles + heading
    ranges = benchmark(shapely_scan, origin[:2], angles, polygons, 0.6)
    np.testing.assert_allclose(ranges, world.lidar.scan(world.data, origin, heading), atol=1e-6)


def test_tick_full(benchmark, world):
    benchmark.group = "control tick (walls-15)"
    u = np.array([0.08, 0.4])  # a slow circle keeps the robot clear of walls
    benchmark(world.step, u)


def test_tick_physics_only(benchmark, world):
    benchmark.group = "control tick (walls-15)"
    u = np.array([0.08, 0.4])
    benchmark(world.physics_step, u)


def test_tick_sensing_only(benchmark, world):
    benchmark.group = "control tick (walls-15)"
    benchmark(world._sense, np.zeros(2), np.zeros(2), False)


@pytest.mark.parametrize("scenario", ["walls-15", "landmarks-15"])
def test_arena_generation_and_compile(benchmark, scenario):
    benchmark.group = "arena generation + compile"
    seeds = iter(range(10**6))
    model, _ = benchmark(lambda: compile_model(make_arena(scenario, next(seeds))))
    assert model.nu == 2


def test_shapely_is_available():
    assert shapely.__version__
