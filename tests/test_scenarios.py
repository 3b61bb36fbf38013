"""Every scenario compiles for the five test seeds; starts are valid; bad arenas fail early."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from trajslam_bench.geometry import ray_cast_segments
from trajslam_bench.world import TEST_SEEDS, ArenaError, World, get_scenario, make_arena, scenario_names
from trajslam_bench.world.layout import START_CLEARANCE, START_HEADING_CLEARANCE
from trajslam_bench.world.mjcf_builder import compile_model
from trajslam_bench.world.user_arena import load_arena

EXPECTED = {"fixed-sensing", "reward-compare", "landmarks-30", "landmarks-15", "wall-1", "walls-15", "walls-5", "maze"}
LANDMARKS = {"landmarks-30": 30, "landmarks-15": 15, "wall-1": 17, "walls-5": 25, "walls-15": 30, "fixed-sensing": 5,
             "reward-compare": 8}


def test_all_thesis_scenarios_are_registered():
    assert EXPECTED <= set(scenario_names())


@pytest.mark.parametrize("name", sorted(EXPECTED))
@pytest.mark.parametrize("seed", TEST_SEEDS)
def test_scenario_compiles_and_start_is_valid(name, seed):
    arena = make_arena(name, seed)
    model, _ = compile_model(arena)
    assert model.nu == 2 and model.ngeom > len(arena.boxes)
    if name in LANDMARKS:
        assert len(arena.landmarks) == LANDMARKS[name]
    start = arena.start_pose
    assert arena.contains(start[:2])
    assert arena.clearance(start[:2]) >= START_CLEARANCE - 1e-9 or not get_scenario(name).randomized
    ahead = ray_cast_segments(start[:2], np.array([start[2]]), arena.segments(), 5.0)[0]
    assert ahead >= START_HEADING_CLEARANCE, "a start never faces a nearby wall"
    # the robot really starts free: no contact with any wall after the first tick
    world = World(get_scenario(name))
    world.reset(seed=seed)
    assert not world.step((0.0, 0.0)).collided


def test_seed_gives_same_arena_bit_for_bit():
    for name in ("walls-15", "landmarks-30", "wall-1"):
        a, b = make_arena(name, 1111), make_arena(name, 1111)
        assert compile_model(a)[1].to_xml() == compile_model(b)[1].to_xml()
        assert not np.array_equal(a.landmarks, make_arena(name, 12).landmarks)


def test_ground_truth_grid_marks_walls_and_free_floor():
    arena = make_arena("walls-15", 12)
    spec = arena.grid_spec()
    grid = arena.ground_truth_grid(spec)
    assert grid.shape == spec.shape and grid.dtype == np.uint8
    for box in arena.obstacles:
        col, row = spec.to_cell(box.center)
        assert grid[row, col] == 0
    free = np.argwhere(grid == 255)
    pts = spec.to_world(free[:, ::-1])
    assert np.min(arena.clearance(pts)) >= 0.0
    assert arena.clearance(pts).mean() > 0.05
    assert (grid == 255).sum() * spec.resolution**2 == pytest.approx(arena.area() - sum(
        4 * b.half_size[0] * b.half_size[1] for b in arena.obstacles), rel=0.03)


def test_exported_arena_reloads_as_a_user_file(tmp_path):
    arena = make_arena("walls-5", 4321)
    path = tmp_path / "arena.xml"
    path.write_text(compile_model(arena)[1].to_xml())
    mujoco.MjModel.from_xml_path(str(path))
    back = load_arena(path)
    # MuJoCo writes 6 significant digits: micrometres
    np.testing.assert_allclose(back.landmarks, arena.landmarks, atol=1e-5)
    np.testing.assert_allclose(back.start_pose, arena.start_pose, atol=1e-5)
    np.testing.assert_allclose(back.boundary, arena.boundary)
    world = World(str(path))
    assert world.reset(seed=0).scan_ranges.shape == (120,)


def test_unknown_scenario_is_a_clear_error():
    with pytest.raises(ArenaError, match="unknown scenario 'walls-99'.*walls-15"):
        World("walls-99")


@pytest.mark.parametrize("body,match", [
    ("<worldbody><geom name='wall_0' type='box' size='0.5 0.01 0.05'/></worldbody>", "no boundary"),
    ("<worldbody><geom name='wall_0' type='box' size='0.5 0.01 0.05' pos='1 1 0'", "not a valid MJCF"),
    ("<worldbody><geom name='boundary_0' type='sphere' size='0.5'/></worldbody>", "must be a box"),
])
def test_malformed_user_arena_is_a_clear_error(tmp_path, body, match):
    path = tmp_path / "bad.xml"
    path.write_text(f"<mujoco>{body}</mujoco>")
    with pytest.raises(ArenaError, match=match):
        World(str(path))


def test_impossible_spawn_is_a_clear_error(tmp_path):
    from trajslam_bench.world.mjcf_builder import MJCF_DIR

    maze = (MJCF_DIR / "maze.xml").read_text()
    inside_obstacle = maze.replace('<site name="start" pos="0.4 0.4 0.001"', '<site name="start" pos="0.4 2.4 0.001"')
    path = tmp_path / "maze_bad.xml"
    path.write_text(inside_obstacle)
    with pytest.raises(ArenaError, match="cannot spawn"):
        World(str(path))


def test_missing_file_is_a_clear_error():
    with pytest.raises(ArenaError, match="does not exist"):
        World("no/such/arena.xml")


def test_obstacles_contribute_four_corner_landmarks_and_keep_their_gap():
    from trajslam_bench.world import Arena, Scenario
    from trajslam_bench.world.layout import boundary_walls, rectangle, sample_obstacles, sample_start_pose

    rng = np.random.default_rng(3)
    boundary = rectangle(3.0, 3.0)
    walls = boundary_walls(boundary)
    boxes = sample_obstacles(rng, boundary, walls, 6, gap=0.2)
    arena = Arena("boxes", 3, boundary, walls + boxes, np.zeros((0, 2)), np.zeros(3))
    arena.start_pose = sample_start_pose(rng, arena)
    assert len(arena.landmarks) == 24
    for i, b in enumerate(boxes):
        others = [o for j, o in enumerate(boxes) if j != i]
        assert min(o.distance(b.corners()).min() for o in others) >= 0.2 - 1e-9
    frame = World(Scenario("boxes", lambda r: arena, randomized=False)).reset(0)
    assert frame.scan_ranges.shape == (120,)
