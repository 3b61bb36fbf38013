"""The world on real MuJoCo physics: motion, faults, reproducibility."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from trajslam_bench.geometry import wrap_angle
from trajslam_bench.world import Arena, Box, PhysicsError, World, register
from trajslam_bench.world.layout import boundary_walls, rectangle
from trajslam_bench.world.scenarios import Scenario


def _arena(boxes=(), landmarks=np.zeros((0, 2)), start=(0.5, 1.0, 0.0), size=(3.0, 2.0)) -> Scenario:
    boundary = rectangle(*size)
    arena = Arena("test", None, boundary, boundary_walls(boundary) + list(boxes), landmarks, start)
    return Scenario("test", lambda rng: arena, randomized=False)


def test_robot_covers_commanded_distance(open_world):
    """2 s at 0.2 m/s: within 10 % of 0.4 m (the wheels need a few ticks to spin up), heading kept."""
    world = open_world
    p0 = world.pose.copy()
    for _ in range(20):
        frame = world.step((0.2, 0.0))
    travelled = np.linalg.norm(frame.pose_true[:2] - p0[:2])
    assert travelled == pytest.approx(0.4, rel=0.10)
    assert abs(wrap_angle(frame.pose_true[2] - p0[2])) < 0.03
    direction = np.arctan2(*(frame.pose_true[:2] - p0[:2])[::-1])
    assert abs(wrap_angle(direction - p0[2])) < 0.03


def test_robot_turns_commanded_heading_but_not_instantly(open_world):
    world = open_world
    p0 = world.pose.copy()
    first = world.step((0.0, 1.0))
    # it starts at rest and must spin its wheels up: the first tick falls short of w * dt
    assert abs(wrap_angle(first.pose_true[2] - p0[2])) < 0.1 - 0.003
    for _ in range(19):
        frame = world.step((0.0, 1.0))
    turned = wrap_angle(frame.pose_true[2] - p0[2])
    assert turned == pytest.approx(2.0, rel=0.10)
    assert np.linalg.norm(frame.pose_true[:2] - p0[:2]) < 0.02, "turning on the spot keeps the position"


def test_odometry_integrates_to_true_motion_without_noise(open_world):
    world = open_world
    pose = world.pose.copy()
    for k in range(40):
        frame = world.step((0.15, 0.6 * np.sin(k / 6)))
        v, w = frame.odometry
        pose = pose + [v * np.cos(pose[2]) * world.dt, v * np.sin(pose[2]) * world.dt, w * world.dt]
    assert np.linalg.norm(pose[:2] - frame.pose_true[:2]) < 0.02
    assert abs(wrap_angle(pose[2] - frame.pose_true[2])) < 0.03


def test_odometry_noise_matches_profile(open_world):
    """Driving straight at constant speed, odometry residuals have the thesis variances."""
    world = World("landmarks-15", noise="thesis")
    world.reset(seed=1)
    world_clean = World("landmarks-15", noise="noiseless")
    world_clean.reset(seed=1)
    diffs = []
    for _ in range(300):
        diffs.append(world.step((0.1, 0.0)).odometry - world_clean.step((0.1, 0.0)).odometry)
    var = np.var(np.array(diffs), axis=0)
    assert var == pytest.approx(world.noise.sim_q, rel=0.25)


def test_robot_stops_at_a_wall_and_reports_the_collision():
    wall = Box.wall_between((1.0, 0.5), (1.0, 1.5))
    world = World(_arena([wall]), noise="noiseless")
    world.reset(seed=0)
    collided = []
    for _ in range(40):
        frame = world.step((0.3, 0.0))
        collided.append(frame.collided)
        assert frame.pose_true[0] < 1.0 - 0.01 - 0.05 + 0.005, "the chassis never passes through the wall"
    assert not collided[0]
    assert any(collided), "pushing into a wall is a collision"
    assert frame.pose_true[0] > 0.9, "it got to the wall"


def test_no_collision_in_open_space(open_world):
    for _ in range(30):
        assert not open_world.step((0.1, 0.2)).collided


def test_same_seed_same_arena_and_same_sensor_stream():
    a, b = World("walls-5"), World("walls-5")
    fa, fb = a.reset(seed=98), b.reset(seed=98)
    assert a.xml == b.xml
    rng = np.random.default_rng(0)
    for _ in range(50):
        u = rng.uniform([-0.1, -1.0], [0.3, 1.0])
        fa, fb = a.step(u), b.step(u)
        for key in ("pose_true", "odometry", "scan_ranges", "landmark_ids", "landmark_ranges", "landmark_bearings"):
            np.testing.assert_array_equal(getattr(fa, key), getattr(fb, key))


def test_reset_sequence_is_reproducible_and_seeds_differ():
    w = World("landmarks-15")
    w.reset(seed=4321)
    seq1 = [w.reset().pose_true for _ in range(3)]
    w.reset(seed=4321)
    seq2 = [w.reset().pose_true for _ in range(3)]
    np.testing.assert_array_equal(seq1, seq2)
    assert not np.allclose(seq1[0], seq1[1])
    assert not np.allclose(World("landmarks-15").reset(seed=12).pose_true, World("landmarks-15").reset(seed=123).pose_true)


def test_bad_commands_and_stepping_before_reset():
    world = World("landmarks-15")
    with pytest.raises(RuntimeError, match="reset"):
        world.step((0.1, 0.0))
    world.reset(seed=12)
    for bad in [(np.nan, 0.0), (0.1,), (0.1, 0.2, 0.3), (np.inf, 0)]:
        with pytest.raises(ValueError, match="command"):
            world.step(bad)


def test_physics_blow_up_is_reported(open_world):
    open_world.data.qvel[0] = np.nan
    with pytest.raises(PhysicsError):
        open_world.step((0.1, 0.0))


def test_mujoco_warnings_are_logged_not_written_to_the_working_directory(open_world, tmp_path, monkeypatch, caplog):
    monkeypatch.chdir(tmp_path)
    open_world.data.qvel[0] = np.nan
    with caplog.at_level(logging.WARNING, logger="trajslam_bench.mujoco"), pytest.raises(PhysicsError):
        open_world.step((0.1, 0.0))
    assert "QVEL" in caplog.text
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT


def test_tipping_over_is_reported(open_world):
    q = open_world.data.qpos
    q[3:7] = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0]  # rolled 90 degrees
    q[2] = 0.1
    with pytest.raises(PhysicsError, match="tipped"):
        open_world.step((0.0, 0.0))


def test_user_registered_scenario_runs():
    def build(rng):
        boundary = rectangle(2.0, 2.0)
        lms = rng.uniform(0.3, 1.7, size=(4, 2))
        return Arena("square-4", None, boundary, boundary_walls(boundary), lms, (1.0, 1.0, 0.0))

    register("test-square-4", build, description="four landmarks", overwrite=True)
    world = World("test-square-4")
    world.reset(seed=3)
    assert len(world.landmarks) == 4
    assert world.arena.name == "test-square-4"
