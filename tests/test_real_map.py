"""The shipped real ROS map (TurtleBot3 World) imported, driven and scored as a user track.

The map is ROBOTIS's TurtleBot3 World as ``map_saver`` wrote it: a hexagonal room with nine
pillars on a 3 x 3 grid 1.1 m apart, at scale 0.5 in the YAML.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import shapely
from shapely import affinity
from shapely.geometry import Point, Polygon
from shapely.geometry import box as rectangle

from trajslam_bench.bench import get_track
from trajslam_bench.bench.leaderboard import run_leaderboard
from trajslam_bench.bench.runner import run_episode
from trajslam_bench.bench.tracks import TRACK_VERSION, arena_track
from trajslam_bench.bench.verify import verify_leaderboard
from trajslam_bench.world import World, get_scenario
from trajslam_bench.world.ros_map import MAPS_DIR, map_occupancy, read_map

MAP = MAPS_DIR / "turtlebot3_world.yaml"


def box_shapes(arena) -> list:
    shapes = []
    for b in arena.boxes:
        r = rectangle(-b.half_size[0], -b.half_size[1], b.half_size[0], b.half_size[1])
        r = affinity.rotate(r, b.yaw, use_radians=True)
        # a hair of growth so that boxes sharing a face merge into one piece
        shapes.append(affinity.translate(r, *b.center).buffer(1e-4))
    return shapes


def test_shipped_map_files_and_licence():
    m = read_map(MAP)
    assert m.scale == 0.5 and m.resolution == pytest.approx(0.05)
    assert m.image.is_file() and m.image.stat().st_size < 500_000
    notes = (MAPS_DIR / "README.md").read_text()
    assert "Apache License 2.0" in notes and "ROBOTIS-GIT/turtlebot3" in notes
    assert "Apache License" in (MAPS_DIR / "LICENSE.turtlebot3").read_text()


@pytest.mark.slow
def test_real_map_imports_as_the_room_with_nine_pillars():
    arena = get_scenario(str(MAP)).make(12)
    m = read_map(MAP)
    pieces = sorted(getattr(u := shapely.unary_union(box_shapes(arena)), "geoms", [u]), key=lambda g: -g.area)
    # the wall ring, then one island per pillar
    assert len(pieces) == 10
    centres = np.array([p.centroid.coords[0] for p in pieces[1:]])
    for axis in (0, 1):
        rows = np.sort(centres[:, axis]).reshape(3, 3)  # three pillars per column (row) of the grid
        assert np.ptp(rows, axis=1).max() < 0.05
        assert np.diff(rows.mean(axis=1)) == pytest.approx([1.1 * m.scale] * 2, abs=0.03)

    # the free area is the map's largest free component, scaled
    cells = map_occupancy(m)
    n, labels = cv2.connectedComponents((cells == 0).astype(np.uint8), connectivity=4)
    largest = max(int((labels == k).sum()) for k in range(1, n))
    free = Polygon(arena.boundary).difference(u)
    assert free.area == pytest.approx(largest * (m.resolution * m.scale) ** 2, rel=0.03)

    # landmarks on the walls' faces, in the room, apart; pillars carry some of them
    lm = np.asarray(arena.landmarks)
    assert len(lm) >= 30
    room = Polygon(arena.boundary).buffer(1e-6)
    assert all(room.contains(Point(p)) for p in lm)
    assert all(u.distance(Point(p)) < 0.01 for p in lm)
    d = np.hypot(*(lm[:, None] - lm[None]).transpose(2, 0, 1)) + np.eye(len(lm))
    assert d.min() >= 0.1 - 1e-9
    assert sum(min(p.distance(Point(q)) for p in pieces[1:]) < 0.01 for q in lm) >= 9

    # the start, per seed, is in the free space clear of every wall, and the world steps there
    for seed in (12, 1111):
        start = get_scenario(str(MAP)).make(seed).start_pose
        assert free.contains(Point(start[:2])) and u.distance(Point(start[:2])) >= 0.15 - 1e-3
    world = World(str(MAP))
    world.reset(seed=12)
    assert len(world.landmarks) == len(lm)
    for _ in range(20):
        frame = world.step((0.05, 0.3))
    assert np.all(np.isfinite(frame.pose_true)) and world.arena.contains(world.pose[:2])


def test_a_track_spec_needs_an_arena_file_and_a_level():
    for spec in (f"{MAP}:middle", f"{MAP}", "notes.txt:high", "wall-1:high"):
        with pytest.raises(KeyError, match="PATH:high"):
            get_track(spec)


@pytest.mark.slow
def test_arena_file_is_a_track_at_either_level(tmp_path: Path):
    high = get_track(f"{MAP}:high")
    assert (high.name, high.level, high.partner, high.metric) == ("turtlebot3_world-high", "high",
                                                                  "shortest-path", "coverage")
    low = arena_track(f"{MAP}:low")
    assert (low.name, low.partner, low.metric) == ("turtlebot3_world-low", "frontier", "rmse_landmarks")
    assert high.scenario_name == "turtlebot3_world" and len(high.seeds) == 5 and high.episodes == 20
    assert high.config_digest() == get_track(f"{MAP}:high").config_digest() != low.config_digest()
    # the built-in tracks' episode defaults, so their version; the file it came from is kept
    assert high.version == low.version == TRACK_VERSION and high.source == f"{MAP}:high"
    # an edited map is another arena: its digest says so though name and version stay
    edited = tmp_path / "turtlebot3_world.yaml"
    image = cv2.imread(str(MAPS_DIR / "turtlebot3_world.pgm"), cv2.IMREAD_UNCHANGED)
    free = np.argwhere(cv2.erode((image == 254).astype(np.uint8), np.ones((15, 15), np.uint8)) > 0)
    cy, cx = free[len(free) // 2]  # the middle of the cells with room around them
    image[cy - 3:cy + 3, cx - 3:cx + 3] = 0  # a new pillar there
    cv2.imwrite(str(tmp_path / "turtlebot3_world.pgm"), image)
    edited.write_text(MAP.read_text())
    other = arena_track(f"{edited}:high")
    assert (other.name, other.version) == (high.name, high.version)
    assert other.config_digest() != high.config_digest()
    with pytest.raises(KeyError, match="registered track"):
        maze = tmp_path / "maze.yaml"
        maze.write_text(MAP.read_text().replace("turtlebot3_world.pgm", str(MAPS_DIR / "turtlebot3_world.pgm")))
        arena_track(f"{maze}:high")


@pytest.mark.slow
def test_episode_on_the_real_map_explores_without_collision():
    config = get_track(f"{MAP}:high").episode_config()
    record = run_episode(config, "frontier", "shortest-path", 12)
    assert record.status == "ok" and not record.collided
    assert record.collision_free == config.n_trajectories
    assert record.coverage > 30.0


@pytest.mark.slow
def test_leaderboard_on_the_real_map_as_a_user_track(tmp_path: Path):
    out = tmp_path / "lb"
    records = run_leaderboard([f"{MAP}:high"], ["frontier"], episodes=1, out=out, workers=1, pictures=False,
                              progress=False)
    assert len(records) == 5 and all(r.status == "ok" and not r.collided for r in records)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["tracks"][0]["name"] == "turtlebot3_world-high"
    assert manifest["episode_config"]["turtlebot3_world-high"]["scenario"] == "turtlebot3_world"
    page = (out / "turtlebot3_world-high.md").read_text()
    assert "Scenario `turtlebot3_world`" in page and "`frontier`" in page
    # the file the track came from travels with the results, so verify rebuilds the track
    assert manifest["tracks"][0]["source"] == f"{MAP}:high"
    report = verify_leaderboard(out, sample=2, workers=1, progress=False)
    assert report.passed and report.counts()["exact"] == 2, report.notes
