"""LIDAR and landmark detector against independent computations on the same model."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from trajslam_bench.geometry import ray_cast_segments
from trajslam_bench.world import Arena, Box, LidarConfig, World
from trajslam_bench.world.layout import boundary_walls, rectangle
from trajslam_bench.world.scenarios import Scenario
from trajslam_bench.world.sensors import OBSTACLE_GEOMGROUP


def _lidar_origin(world):
    x, y, _ = world.pose
    return np.array([x, y, world.data.qpos[world._free_qpos + 2] + world._lidar_z])


@pytest.mark.parametrize("scenario,seed", [("walls-15", 12), ("walls-15", 98), ("maze", 0), ("walls-5", 1111)])
def test_scan_agrees_with_independent_ray_casts(scenario, seed):
    world = World(scenario, noise="noiseless")
    world.reset(seed=seed)
    for _ in range(8):
        world.step((0.1, 0.5))
    frame = world.frame
    origin = _lidar_origin(world)
    world_angles = frame.scan_angles + frame.pose_true[2]
    # 1) MuJoCo's single-ray mj_ray, one call per ray
    single = []
    for a in world_angles:
        d = mujoco.mj_ray(world.model, world.data, origin, np.array([np.cos(a), np.sin(a), 0.0]),
                          OBSTACLE_GEOMGROUP, 1, -1, np.zeros(1, np.int32))
        single.append(world.lidar_config.max_range if d < 0 else min(d, world.lidar_config.max_range))
    np.testing.assert_allclose(frame.scan_ranges, single, atol=1e-9)
    # 2) pure 2D geometry on the arena's box outlines, no MuJoCo at all
    analytic = ray_cast_segments(origin[:2], world_angles, world.arena.segments(), world.lidar_config.max_range)
    np.testing.assert_allclose(frame.scan_ranges, analytic, atol=1e-6)
    assert (frame.scan_ranges < world.lidar_config.max_range).any(), "the test should see some walls"


def test_rays_never_see_the_robot(open_world):
    """Far from every wall every ray reads max range: wheels, casters and chassis are invisible."""
    open_world.data.qpos[0:2] = [1.5, 1.5]
    open_world.step((0.0, 0.0))
    assert open_world.arena.clearance([1.5, 1.5]) > 0.7
    np.testing.assert_array_equal(open_world.frame.scan_ranges, 0.6)


def test_fan_configuration_and_validation():
    cfg = LidarConfig(n_rays=60, resolution=np.radians(2.0), max_range=0.4)
    assert len(cfg.angles) == 60
    assert cfg.angles[0] == pytest.approx(-cfg.angles[-1])
    assert np.diff(cfg.angles) == pytest.approx(np.radians(2.0))
    world = World("walls-15", lidar=cfg)
    frame = world.reset(seed=12)
    assert frame.scan_ranges.shape == (60,) and frame.scan_ranges.max() <= 0.4
    for bad in [dict(n_rays=0), dict(max_range=-0.6), dict(resolution=0.0), dict(n_rays=200, resolution=np.radians(3))]:
        with pytest.raises(ValueError):
            LidarConfig(**bad)


def _wall_scene():
    boundary = rectangle(3.0, 2.0)
    wall = Box.wall_between((0.8, 0.7), (0.8, 1.3))
    landmarks = np.array([[1.05, 1.0],   # behind the wall, 0.55 m away
                          [0.5, 1.55],   # in the open, 0.55 m away
                          [1.5, 1.0]])   # in the open but beyond range
    arena = Arena("occluded", None, boundary, boundary_walls(boundary) + [wall], landmarks, (0.5, 1.0, 0.0))
    return Scenario("occluded", lambda rng: arena, randomized=False)


def test_landmark_behind_a_wall_is_not_observed():
    world = World(_wall_scene(), noise="noiseless")
    frame = world.reset(seed=0)
    lms = world.landmarks
    behind, open_, far = len(lms) - 3, len(lms) - 2, len(lms) - 1
    assert behind not in frame.landmark_ids
    assert open_ in frame.landmark_ids
    assert far not in frame.landmark_ids
    # the wall's own near end points are visible: the corner a landmark marks never hides it
    wall_ends = [i for i, b in enumerate(world.arena.landmark_box) if b >= 0 and world.arena.boxes[b].kind == "wall"]
    assert set(wall_ends) <= set(frame.landmark_ids.tolist())


def test_landmark_observations_are_range_bearing_in_robot_frame():
    world = World(_wall_scene(), noise="noiseless")
    frame = world.reset(seed=0)
    pose = frame.pose_true
    for i, r, b in zip(frame.landmark_ids, frame.landmark_ranges, frame.landmark_bearings):
        lm = world.landmarks[i]
        assert r == pytest.approx(np.hypot(*(lm - pose[:2])), abs=1e-9)
        expected = np.arctan2(lm[1] - pose[1], lm[0] - pose[0]) - pose[2]
        assert np.cos(b - expected) == pytest.approx(1.0, abs=1e-12)
        assert -np.pi <= b < np.pi


def test_landmark_noise_has_the_profile_variance():
    world = World(_wall_scene(), noise="thesis")
    world.reset(seed=0)
    open_ = len(world.landmarks) - 2
    true = np.hypot(*(world.landmarks[open_] - world.pose[:2]))
    ranges = []
    for _ in range(400):
        f = world.step((0.0, 0.0))
        ranges.extend(f.landmark_ranges[f.landmark_ids == open_] - true)
    assert np.var(ranges) == pytest.approx(world.noise.sim_r[0], rel=0.25)
