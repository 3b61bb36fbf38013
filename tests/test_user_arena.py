"""Hand-written MJCF arena files: derived boundaries, and a clear error for every bad file.

The files are written here the way a user writes them: axis-aligned box geoms named
``boundary_*`` / ``wall_*``, sites named ``landmark_*`` / ``sensing_*`` / ``start``.
"""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from trajslam_bench.bench import run_episode
from trajslam_bench.envs import EpisodeConfig
from trajslam_bench.world import TEST_SEEDS, ArenaError, World, get_scenario, make_arena
from trajslam_bench.world.mjcf_builder import MJCF_DIR, compile_model
from trajslam_bench.world.user_arena import load_arena

T = 0.02  # wall thickness

# An L-shaped room: a 3 m x 1.5 m lower arm and a 1.5 m x 1.5 m upper-left arm.
L_ROOM = Polygon([(0, 0), (3, 0), (3, 1.5), (1.5, 1.5), (1.5, 3), (0, 3)])


def box(name: str, x0: float, y0: float, x1: float, y1: float) -> str:
    """An upright box geom spanning ``[x0, x1] x [y0, y1]``, 0.1 m high."""
    return (f'<geom name="{name}" type="box" pos="{(x0 + x1) / 2:g} {(y0 + y1) / 2:g} 0.05" '
            f'size="{(x1 - x0) / 2:g} {(y1 - y0) / 2:g} 0.05"/>')


def site(name: str, x: float, y: float, yaw_deg: float | None = None) -> str:
    euler = f' euler="0 0 {yaw_deg:g}"' if yaw_deg is not None else ""
    return f'<site name="{name}" pos="{x:g} {y:g} 0.1"{euler}/>'


L_WALLS = {
    "boundary_0": (-T, -T, 3 + T, 0),        # south
    "boundary_1": (3, -T, 3 + T, 1.5 + T),   # east of the lower arm
    "boundary_2": (1.5, 1.5, 3 + T, 1.5 + T),  # north of the lower arm
    "boundary_3": (1.5, 1.5, 1.5 + T, 3 + T),  # east of the upper arm
    "boundary_4": (-T, 3, 1.5 + T, 3 + T),   # north
    "boundary_5": (-T, -T, 0, 3 + T),        # west
}
L_SITES = [site("landmark_0", 0.5, 0.5), site("landmark_1", 2.5, 0.7), site("landmark_2", 0.6, 2.5),
           site("landmark_3", 1.2, 1.3)]


def arena_file(tmp_path, walls=None, extra=(), numeric: str | None = None, name: str = "room.xml"):
    """Write an arena file: the L room's walls (or ``walls``) plus ``extra`` elements."""
    walls = L_WALLS if walls is None else walls
    custom = f'<custom><numeric name="boundary" data="{numeric}"/></custom>' if numeric is not None else ""
    body = "\n    ".join([box(n, *w) for n, w in walls.items()] + list(extra))
    path = tmp_path / name
    path.write_text(f'<mujoco model="room">\n  {custom}\n  <worldbody>\n    {body}\n  </worldbody>\n</mujoco>\n')
    return path


# ---------------------------------------------------------------- a room that is not a box
def test_l_room_without_numeric_gets_its_true_polygon(tmp_path):
    arena = load_arena(arena_file(tmp_path, extra=L_SITES))
    polygon = Polygon(arena.boundary)
    assert polygon.exterior.is_ccw
    assert polygon.symmetric_difference(L_ROOM).area < 1e-9
    assert len(arena.boundary) == 6
    assert arena.area() == pytest.approx(L_ROOM.area)
    # the bounding box's missing quarter is outside, for the scorer's grid as much as for spawns
    assert not arena.contains(np.array([2.25, 2.25]))
    spec = arena.grid_spec()
    col, row = spec.to_cell((2.25, 2.25))
    assert arena.ground_truth_grid(spec)[row, col] == 0


@pytest.mark.slow
def test_robot_never_leaves_an_l_room_without_numeric(tmp_path):
    """Random starts and random driving (collisions allowed): the true pose stays in the L."""
    world = World(str(arena_file(tmp_path, extra=L_SITES)))
    rng = np.random.default_rng(7)
    for seed in TEST_SEEDS:
        frame = world.reset(seed=seed)
        poses = [frame.pose_true]
        for _ in range(30):
            command = (rng.uniform(-0.1, 0.3), rng.uniform(-1.5, 1.5))
            poses += [world.step(command).pose_true for _ in range(10)]
        poses = np.array(poses)
        assert all(L_ROOM.contains(Point(p)) for p in poses[:, :2]), f"seed {seed} left the room"
        assert L_ROOM.contains(Point(poses[0, :2]).buffer(0.05)), f"seed {seed} spawned in a wall"


def test_episode_in_an_l_room_stays_inside_and_scores(tmp_path):
    path = arena_file(tmp_path, extra=L_SITES)
    poses = []
    result = run_episode(EpisodeConfig(scenario=str(path), n_trajectories=3), "nearest-landmark", "shortest-path",
                         seed=TEST_SEEDS[1],
                         on_tick=lambda record: poses.append(record.pose_true))
    assert len(poses) > 25
    assert all(L_ROOM.contains(Point(p[:2])) for p in poses)
    assert result["coverage"] > 0 and result["explored_share"] > 0


def test_hairline_gaps_between_hand_written_walls_are_closed(tmp_path):
    walls = dict(L_WALLS, boundary_3=(1.5, 1.5 + 0.0005, 1.5 + T, 3 + T))  # 0.5 mm short of boundary_2
    arena = load_arena(arena_file(tmp_path, walls=walls, extra=L_SITES))
    assert Polygon(arena.boundary).symmetric_difference(L_ROOM).area < 1e-5


def test_rotated_room_without_numeric(tmp_path):
    """A square room turned by 30 degrees about its centre: the polygon turns with it."""
    walls = "\n".join(
        f'<body euler="0 0 30" pos="1 1 0">{box(f"boundary_{i}", *w)}</body>'
        for i, w in enumerate([(-1 - T, -1 - T, 1 + T, -1), (1, -1 - T, 1 + T, 1 + T),
                               (-1 - T, 1, 1 + T, 1 + T), (-1 - T, -1 - T, -1, 1 + T)]))
    arena = load_arena(arena_file(tmp_path, walls={}, extra=[walls, site("landmark_0", 1.2, 0.9)]))
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    square = Polygon([(1 + c * x - s * y, 1 + s * x + c * y) for x, y in [(-1, -1), (1, -1), (1, 1), (-1, 1)]])
    assert Polygon(arena.boundary).symmetric_difference(square).area < 1e-9


# ---------------------------------------------------------------- bad files
def without(name: str) -> dict:
    return {k: v for k, v in L_WALLS.items() if k != name}


BAD_FILES = {
    "open walls": (dict(walls=without("boundary_3")),
                   r"boundary_\* boxes do not enclose a room.*geom 'boundary_(2|4)' ends at"),
    "two rooms": (dict(walls=dict(L_WALLS, boundary_6=(0, 1.5 - T / 2, 1.5, 1.5 + T / 2))),
                  r"enclose 2 separate rooms.*numeric name=\"boundary\""),
    "odd numeric": (dict(numeric="0 0 3 0 3 1.5 1.5 1.5 1.5 3 0"),
                    r'<numeric name="boundary"> holds 11 values; it needs x y pairs'),
    "short numeric": (dict(numeric="0 0 3 0"), r'<numeric name="boundary"> has 2 vertices'),
    "bow-tie numeric": (dict(numeric="0 0 3 0 0 3 3 3"), r'<numeric name="boundary"> is not a simple polygon'),
    "numeric past the walls": (dict(walls=without("boundary_3"), numeric="0 0 3 0 3 1.5 1.5 1.5 1.5 3 0 3"),
                               r"boxes do not enclose the boundary polygon.*boundary_(2|4)"),
    "numeric short of the room": (dict(numeric="0 0 3 0 3 1.5 0 1.5"),
                                  r'<numeric name="boundary"> leaves out part of the room.*can drive to'),
    "landmark outside": (dict(extra=[site("landmark_7", 2.4, 2.4)]),
                         r"site 'landmark_7' at \(2.400, 2.400\) lies outside the boundary polygon"),
    "wall end outside": (dict(extra=[box("wall_0", 1.0, 2.0, 2.2, 2.0 + T)]),
                         r"geom 'wall_0' has its end point \(2.200, 2.010\) outside the boundary"),
    "sensing outside": (dict(extra=[site("sensing_0", 0.5, 1.0), site("sensing_1", 2.0, 2.0)]),
                        r"site 'sensing_1' at \(2.000, 2.000\) lies outside the boundary polygon"),
    "sensing in a wall": (dict(extra=[box("wall_0", 0.5, 0.8, 1.2, 0.8 + T), site("sensing_0", 0.8, 0.81)]),
                          r"site 'sensing_0' at \(0.800, 0.810\) lies inside geom 'wall_0'.*cannot reach"),
    "start outside": (dict(extra=[site("start", 2.2, 2.2, 0)]),
                      r"cannot spawn at site 'start' \(2.200, 2.200\): it lies outside the boundary"),
    "start in a wall": (dict(extra=[box("wall_0", 0.5, 0.8, 1.2, 0.8 + T), site("start", 0.9, 0.81, 0)]),
                        r"cannot spawn at site 'start' \(0.900, 0.810\): it is inside geom 'wall_0'"),
    "start at a wall": (dict(extra=[site("start", 0.03, 1.0, 0)]),
                        r"site 'start' \(0.030, 1.000\): it is 0.030 m from geom 'boundary_5'"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_arena_file_names_the_file_the_element_and_the_problem(tmp_path, case):
    kwargs, match = BAD_FILES[case]
    path = arena_file(tmp_path, **{**kwargs, "extra": L_SITES + kwargs.get("extra", [])})
    with pytest.raises(ArenaError, match=re.escape(str(path)) + ": .*" + match):
        World(str(path))
    with pytest.raises(ArenaError, match=match):
        load_arena(path)


def test_the_built_in_exports_and_maze_pass_every_check(tmp_path):
    for name, seed in (("walls-15", 12), ("fixed-sensing", 0), ("maze", 0)):
        path = tmp_path / f"{name}.xml"
        path.write_text(compile_model(make_arena(name, seed))[1].to_xml())
        assert len(load_arena(path).landmarks) == len(make_arena(name, seed).landmarks)


# ---------------------------------------------------------------- files and scenario properties
def test_mjcf_suffix_is_accepted_like_xml(tmp_path):
    path = tmp_path / "maze.mjcf"
    shutil.copy(MJCF_DIR / "maze.xml", path)
    world = World(str(path))
    assert world.reset(seed=0).scan_ranges.shape == (120,)
    assert get_scenario(path).make(0).landmarks.shape == make_arena("maze").landmarks.shape
    with pytest.raises(ArenaError, match="does not exist"):
        World(str(tmp_path / "missing.MJCF"))


def test_has_fixed_locations(tmp_path):
    assert get_scenario("fixed-sensing").has_fixed_locations
    assert not get_scenario("walls-5").has_fixed_locations
    with_sites = arena_file(tmp_path, extra=L_SITES + [site("sensing_0", 0.5, 1.0), site("sensing_1", 2.5, 0.5)])
    scenario = get_scenario(with_sites)
    assert scenario.has_fixed_locations
    np.testing.assert_allclose(scenario.make(0).sensing_locations, [[0.5, 1.0], [2.5, 0.5]])


def test_generated_walls_of_an_l_room_close_it_without_entering_it(tmp_path):
    """``boundary_walls`` on a non-convex polygon: walls outside the room, closed, and the file reloads."""
    from trajslam_bench.world import Arena
    from trajslam_bench.world.layout import boundary_walls

    boundary = np.asarray(L_ROOM.exterior.coords)[:-1]
    walls = boundary_walls(boundary)
    assert max(Polygon(b.corners()).intersection(L_ROOM).area for b in walls) < 1e-12
    arena = Arena("l-room", None, boundary, walls, np.array([[0.5, 0.5]]), (0.5, 1.0, 0.0))
    path = tmp_path / "l.xml"
    path.write_text(compile_model(arena)[1].to_xml().replace('<numeric name="boundary"', '<numeric name="unused"'))
    assert Polygon(load_arena(path).boundary).symmetric_difference(L_ROOM).area < 1e-9
