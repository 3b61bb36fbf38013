"""ROS map_server maps as arenas: a synthetic map written here, imported and driven on MuJoCo.

The map (80 x 60 px at 0.02 m, row 0 the top): unknown all round; a room of free pixels
(rows 10-49, columns 10-69) inside a 2 px occupied wall with a gap to unknown space in its
west side; a 10 x 10 px occupied obstacle in the room; a small free pocket outside.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from trajslam_bench.world import ArenaError, World, get_scenario
from trajslam_bench.world.ros_map import load_map_arena, map_occupancy, map_scenario, read_map
from trajslam_bench.world.user_arena import load_arena

RES = 0.02
H, W = 60, 80
ROOM = (10, 50, 10, 70)  # rows r0:r1, columns c0:c1 (half-open) of free pixels
OBSTACLE = (25, 35, 30, 40)
POCKET = (2, 6, 2, 6)
FREE_V, OCC_V, UNKNOWN_V = 254, 0, 205


def map_image() -> np.ndarray:
    img = np.full((H, W), UNKNOWN_V, np.uint8)
    r0, r1, c0, c1 = ROOM
    img[r0 - 2:r1 + 2, c0 - 2:c1 + 2] = OCC_V
    img[r0:r1, c0:c1] = FREE_V
    img[28:34, c0 - 2:c0] = UNKNOWN_V  # a gap in the west wall: the scan saw nothing there
    r0, r1, c0, c1 = OBSTACLE
    img[r0:r1, c0:c1] = OCC_V
    r0, r1, c0, c1 = POCKET
    img[r0:r1, c0:c1] = FREE_V
    return img


def write_map(tmp_path: Path, img: np.ndarray | None = None, name: str = "room", suffix: str = ".pgm",
              **keys) -> Path:
    """The map's image and YAML; ``keys`` override or (with value None) drop YAML keys."""
    cv2.imwrite(str(tmp_path / f"{name}{suffix}"), map_image() if img is None else img)
    doc = {"image": f"{name}{suffix}", "resolution": RES, "origin": "[0.0, 0.0, 0.0]", "negate": 0,
           "occupied_thresh": 0.65, "free_thresh": 0.196, "mode": "trinary"}
    doc.update(keys)
    text = "".join(f"{k}: {v}\n" for k, v in doc.items() if v is not None)
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


def point(x_px: float, y_px: float, origin=(0.0, 0.0, 0.0), scale: float = 1.0) -> np.ndarray:
    """Arena metres of a point in pixel units from the image's bottom-left corner (the origin)."""
    c, s = np.cos(origin[2]), np.sin(origin[2])
    return scale * (np.array([[c, -s], [s, c]]) @ (np.array([x_px, y_px]) * RES) + origin[:2])


def centre(row: float, col: float, origin=(0.0, 0.0, 0.0), scale: float = 1.0) -> np.ndarray:
    """Centre of pixel (row, col): row 0 is the top."""
    return point(col + 0.5, H - row - 0.5, origin, scale)


def pixels(rect, step: int = 1):
    r0, r1, c0, c1 = rect
    return [(r, c) for r in range(r0, r1, step) for c in range(c0, c1, step)]


def corners_of(rect, origin=(0.0, 0.0, 0.0), scale: float = 1.0) -> np.ndarray:
    """The four outer corners of a pixel rectangle in arena metres."""
    r0, r1, c0, c1 = rect
    return np.array([point(x, y, origin, scale) for x in (c0, c1) for y in (H - r0, H - r1)])


@pytest.fixture
def room(tmp_path) -> Path:
    return write_map(tmp_path)


# ---------------------------------------------------------------- what the import makes
def test_walls_cover_the_occupied_cells_and_leave_the_free_ones_free(room):
    arena = load_map_arena(room, np.random.default_rng(0))
    cells = map_occupancy(read_map(room))
    room_free = [(r, c) for r, c in pixels(ROOM) if cells[r, c] == 0]
    for r, c in room_free:
        p = centre(r, c)
        assert arena.clearance(p) > 0, (r, c)
        assert arena.contains(p), (r, c)
    occupied = np.argwhere(cells == 1)
    # every occupied pixel of the room's wall and of the obstacle is inside a box
    clearance = arena.clearance(np.array([centre(r, c) for r, c in occupied]))
    assert np.all(clearance == 0)
    # the gap in the west wall is closed: its pixels (unknown) are walls too
    assert np.all(arena.clearance(np.array([centre(r, 9) for r in range(28, 34)])) == 0)
    # few boxes: merged runs, not one per pixel
    assert len(arena.boxes) < 30
    assert {b.kind for b in arena.boxes} == {"boundary"}


def test_boundary_encloses_the_free_region_and_not_the_pocket(room):
    arena = load_map_arena(room, np.random.default_rng(0))
    polygon = Polygon(arena.boundary)
    assert polygon.is_valid and polygon.exterior.is_ccw
    expected = Polygon(corners_of(ROOM)[[0, 1, 3, 2]])
    assert polygon.symmetric_difference(expected).area < 1e-9
    assert not arena.contains(centre(3, 3))  # the pocket: free, but not the largest free component
    # the scorer's ground truth: the obstacle is not free, the room is
    spec = arena.grid_spec()
    grid = arena.ground_truth_grid(spec)
    for (r, c), want in (((30, 35), 0), ((15, 15), 255), ((45, 60), 255)):
        col, row = spec.to_cell(centre(r, c))
        assert grid[row, col] == want


def test_landmarks_sit_at_the_corners(room):
    arena = load_map_arena(room, np.random.default_rng(0))
    corners = np.concatenate([corners_of(ROOM), corners_of(OBSTACLE)])
    d = np.linalg.norm(arena.landmarks[:, None] - corners[None], axis=2)
    assert len(arena.landmarks) == 8
    assert np.all(d.min(axis=1) < 1e-9)  # every landmark is a corner
    assert np.all(d.min(axis=0) < 1e-9)  # every corner has its landmark
    assert np.all(Polygon(arena.boundary).buffer(1e-6).covers([Point(p) for p in arena.landmarks]))


def test_same_seed_same_arena_and_starts_follow_the_spawn_rule(room):
    a, b = load_map_arena(room, np.random.default_rng(12)), load_map_arena(room, np.random.default_rng(12))
    assert a.boxes == b.boxes
    np.testing.assert_array_equal(a.boundary, b.boundary)
    np.testing.assert_array_equal(a.landmarks, b.landmarks)
    np.testing.assert_array_equal(a.start_pose, b.start_pose)
    scenario = get_scenario(str(room))
    starts = np.array([scenario.make(seed).start_pose for seed in (12, 1111, 98, 4321, 123)])
    assert len(np.unique(starts[:, :2], axis=0)) == 5
    np.testing.assert_array_equal(scenario.make(98).start_pose, map_scenario(room).make(98).start_pose)
    arena = scenario.make(0)
    assert np.all(arena.clearance(starts[:, :2]) >= 0.15)
    assert np.all(arena.contains(starts[:, :2]))


def test_world_from_a_map_yaml_steps(room):
    world = World(str(room))
    frame = world.reset(seed=12)
    assert len(world.landmarks) == 8
    for _ in range(20):
        frame = world.step((0.05, 0.3))
    assert np.all(np.isfinite(frame.odometry)) and np.all(np.isfinite(frame.pose_true))
    assert world.arena.contains(world.pose[:2])


@pytest.mark.slow
def test_cli_writes_an_mjcf_that_loads_back_and_a_picture(room, tmp_path):
    xml, png = tmp_path / "out" / "room.xml", tmp_path / "out" / "room.png"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parent.parent),
                                                       os.environ.get("PYTHONPATH", "")]))
    done = subprocess.run([sys.executable, "-m", "trajslam_bench.cli", "arena", "--from-map", str(room),
                           "--scale", "2", "-o", str(xml), "--png", str(png)], capture_output=True, text=True,
                          env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "at scale 2" in done.stdout and "8 landmarks" in done.stdout
    assert png.stat().st_size > 0
    # the MJCF passes the user-arena checks: closed walls, landmarks and start inside
    back = load_arena(xml)
    np.testing.assert_allclose(back.landmarks, load_map_arena(room, scale=2.0).landmarks, atol=1e-6)


def test_cli_arena_needs_a_scenario_or_a_map(room, capsys):
    from trajslam_bench.cli import main

    assert main(["arena", "--png", "x.png"]) != 0
    assert main(["arena", "wall-1", "--scale", "2", "--png", "x.png"]) != 0


# ---------------------------------------------------------------- the ROS conventions
def test_negate_gives_the_same_arena(room, tmp_path):
    (tmp_path / "neg").mkdir()
    negated = write_map(tmp_path / "neg", 255 - map_image(), negate=1, occupied_thresh=0.65, free_thresh=0.196)
    a, b = load_map_arena(room), load_map_arena(negated)
    assert a.boxes == b.boxes
    np.testing.assert_array_equal(a.landmarks, b.landmarks)


def test_origin_yaw_and_scale(tmp_path):
    origin = (1.0, -2.0, np.pi / 2)
    path = write_map(tmp_path, origin=f"[{origin[0]}, {origin[1]}, {origin[2]!r}]", scale=0.75)
    arena = load_map_arena(path)
    corners = np.concatenate([corners_of(ROOM, origin=origin, scale=0.75),
                              corners_of(OBSTACLE, origin=origin, scale=0.75)])
    d = np.linalg.norm(arena.landmarks[:, None] - corners[None], axis=2)
    assert np.all(d.min(axis=1) < 1e-9) and np.all(d.min(axis=0) < 1e-9)
    assert all(b.yaw == pytest.approx(np.pi / 2) for b in arena.boxes)
    assert arena.clearance(centre(30, 35, origin=origin, scale=0.75)) == 0  # the obstacle
    assert arena.clearance(centre(15, 15, origin=origin, scale=0.75)) > 0
    # the argument overrides the YAML's scale
    assert load_map_arena(path, scale=1.0).area() == pytest.approx(arena.area() / 0.75 ** 2)


def test_png_with_trinary_and_scale_modes(tmp_path):
    for mode in ("trinary", "scale"):
        (tmp_path / mode).mkdir()
        path = write_map(tmp_path / mode, suffix=".png", mode=mode)
        assert len(load_map_arena(path).landmarks) == 8


# ---------------------------------------------------------------- every error names the file
@pytest.mark.parametrize(("keys", "message"), [
    ({"resolution": None}, "missing key resolution"),
    ({"origin": None, "free_thresh": None}, "missing keys origin, free_thresh"),
    ({"resolution": 0}, "resolution must be > 0"),
    ({"resolution": -0.05}, "resolution must be > 0"),
    ({"resolution": "fine"}, "resolution must be a finite number"),
    ({"free_thresh": 0.7}, r"free_thresh \(0.7\) must be below occupied_thresh \(0.65\)"),
    ({"occupied_thresh": 1.5}, r"occupied_thresh must lie in \[0, 1\]"),
    ({"origin": "[0, 0]"}, r"origin must be \[x, y, yaw\]"),
    ({"negate": 2}, "negate must be 0 or 1"),
    ({"mode": "fancy"}, "mode must be one of trinary, scale, raw"),
    ({"scale": 0}, "scale must be > 0"),
    ({"image": "nowhere.pgm"}, "image .*nowhere.pgm.* does not exist"),
])
def test_bad_yaml_values_are_arena_errors(tmp_path, keys, message):
    path = write_map(tmp_path, **keys)
    with pytest.raises(ArenaError, match=message) as err:
        load_map_arena(path)
    assert str(path) in str(err.value)


def test_no_free_space_unreadable_image_and_missing_file(tmp_path):
    path = write_map(tmp_path, np.full((H, W), UNKNOWN_V, np.uint8))
    with pytest.raises(ArenaError, match=f"{path}: no free space"):
        World(str(path))
    (tmp_path / "room.pgm").write_text("not an image")
    with pytest.raises(ArenaError, match=f"{path}: image .* cannot be read"):
        load_map_arena(path)
    with pytest.raises(ArenaError, match="map file .*missing.yaml.* does not exist"):
        get_scenario(str(tmp_path / "missing.yaml"))
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ArenaError, match="list.yaml: a ROS map YAML must be a mapping"):
        load_map_arena(tmp_path / "list.yaml")
    (tmp_path / "bad.yaml").write_text("image: [unclosed\n")
    with pytest.raises(ArenaError, match="bad.yaml: not a valid YAML file"):
        load_map_arena(tmp_path / "bad.yaml")


def test_a_map_where_the_robot_cannot_fit_is_an_arena_error(tmp_path):
    img = np.full((H, W), OCC_V, np.uint8)
    img[20:24, 20:60] = FREE_V  # a corridor 8 cm wide: narrower than the robot's 0.3 m keep-out
    path = write_map(tmp_path, img)
    with pytest.raises(ArenaError, match=f"{path}: the robot cannot spawn anywhere"):
        load_map_arena(path)


# ---------------------------------------------------------------- HouseExpo-style room polygons
HOUSE = [[0, 0], [3, 0], [3, 2], [1.8, 2], [1.8, 1.2], [1.5, 1.2], [1.5, 2], [0, 2]]  # a notch: two rooms


def write_house(tmp_path: Path, verts=HOUSE, **keys) -> Path:
    import json

    path = tmp_path / "house.json"
    path.write_text(json.dumps({"id": "demo", "bbox": {"min": [0, 0], "max": [3, 2]}, "verts": verts, **keys}))
    return path


def test_room_polygon_is_the_boundary_its_corners_the_landmarks(tmp_path):
    from trajslam_bench.world.polygon_map import load_polygon_arena

    path = write_house(tmp_path, verts=HOUSE[::-1] + [HOUSE[-1]])  # clockwise, closing repeat
    arena = load_polygon_arena(path, np.random.default_rng(12))
    assert Polygon(arena.boundary).exterior.is_ccw
    assert Polygon(arena.boundary).symmetric_difference(Polygon(HOUSE)).area < 1e-9
    d = np.linalg.norm(arena.landmarks[:, None] - np.array(HOUSE, float)[None], axis=2)
    assert len(arena.landmarks) == 8 and np.all(d.min(axis=0) < 1e-9)
    assert not arena.contains(np.array([1.65, 1.6]))  # in the notch, between the rooms
    world = World(str(path))
    world.reset(seed=98)
    for _ in range(10):
        frame = world.step((0.05, 0.2))
    assert np.all(np.isfinite(frame.pose_true))
    # scale from the file, overridden by the argument
    half = write_house(tmp_path, scale=0.5)
    assert load_polygon_arena(half).area() == pytest.approx(Polygon(HOUSE).area / 4)
    assert load_polygon_arena(half, scale=1.0).area() == pytest.approx(Polygon(HOUSE).area)


def test_cli_imports_a_room_polygon(tmp_path, capsys):
    from trajslam_bench.cli import main

    xml = tmp_path / "house.xml"
    assert main(["arena", "--from-map", str(write_house(tmp_path)), "-o", str(xml)]) == 0
    assert "8 landmarks" in capsys.readouterr().out
    assert len(load_arena(xml).landmarks) == 8


@pytest.mark.parametrize(("text", "message"), [
    ('{"bbox": [0, 0, 1, 1]}', 'needs "verts"'),
    ('{"verts": [[0, 0], [1, 0]]}', "has 2 vertices"),
    ('{"verts": [[0, 0], [1, 1], [1, 0], [0, 1]]}', "not a simple polygon"),
    ('{"verts": [0, 1, 2]}', r"list of \[x, y\] pairs"),
    ('{"verts": [[0, 0], [2, 0], [2, 2]], "scale": -1}', "scale must be a number > 0"),
    ("{not json", "not a valid JSON file"),
])
def test_bad_room_polygons_are_arena_errors(tmp_path, text, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ArenaError, match=f"{path}: .*{message}"):
        get_scenario(str(path))


# ---------------------------------------------------------------- registry, pickling, edges
def test_register_map_and_a_world_that_pickles(room, monkeypatch):
    import pickle

    from trajslam_bench.world import register_map, scenario_names, scenarios

    scenario_names()  # the built-ins first, then a registry this test may change and give back
    monkeypatch.setattr(scenarios, "_REGISTRY", dict(scenarios._REGISTRY))
    scenario = register_map("test-ros-room", room, scale=1.0)
    assert "test-ros-room" in scenario_names() and get_scenario("test-ros-room") is scenario
    assert scenario.make(12).name == "test-ros-room"
    world = World(str(room))
    world.reset(seed=4321)
    clone = pickle.loads(pickle.dumps(world))
    np.testing.assert_array_equal(clone.arena.start_pose, world.arena.start_pose)
    np.testing.assert_array_equal(clone.reset(seed=4321).pose_true, World(str(room)).reset(seed=4321).pose_true)


def test_free_space_up_to_the_image_edge_is_walled_in(tmp_path):
    img = np.full((H, W), FREE_V, np.uint8)
    img[25:35, 30:40] = OCC_V
    arena = load_map_arena(write_map(tmp_path, img))
    assert Polygon(arena.boundary).area == pytest.approx(W * H * RES ** 2)
    # just outside the image on every side is a wall
    for p in ((-RES / 2, 0.5), (W * RES + RES / 2, 0.5), (0.5, -RES / 2), (0.5, H * RES + RES / 2)):
        assert arena.clearance(np.array(p)) == 0, p
    assert arena.clearance(centre(30, 35)) == 0
