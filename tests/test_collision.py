"""Predicted collisions (footprint sweep), free-space paths and the goal tracker, on hand-drawn grids."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.control import GoalTracker, PDFollower, RotateToHeading
from trajslam_bench.geometry import GridSpec
from trajslam_bench.mapping import FREE, OCCUPIED, UNKNOWN
from trajslam_bench.planning.collision import ClearanceMap, densify_path, sweep_footprint
from trajslam_bench.planning.paths import FreeSpacePaths

RES = 0.005
SPEC = GridSpec.covering(0.0, 0.0, 2.0, 1.0, resolution=RES, margin=0.0)


def room(wall_x: float | None = 1.0, gap: tuple[float, float] | None = None, unknown_right_of: float | None = None):
    """A free 2 m x 1 m room with an optional wall at x = wall_x (with an optional gap in y)."""
    grid = np.full(SPEC.shape, FREE, np.uint8)
    grid[0, :] = grid[-1, :] = OCCUPIED
    grid[:, 0] = grid[:, -1] = OCCUPIED
    if wall_x is not None:
        c = int(wall_x / RES)
        grid[:, c:c + 2] = OCCUPIED
        if gap is not None:
            grid[int(gap[0] / RES):int(gap[1] / RES), c:c + 2] = FREE
    if unknown_right_of is not None:
        grid[1:-1, int(unknown_right_of / RES):-1] = UNKNOWN
    return grid


def test_clearance_is_conservative_and_tight():
    cmap = ClearanceMap(room(), SPEC)
    xs = np.linspace(0.3, 0.95, 30)
    pts = np.column_stack((xs, np.full_like(xs, 0.5)))
    got = cmap.clearance(pts)
    true = 1.0 - xs  # distance to the wall face at x = 1.0
    horizon = cmap.horizon
    near = true < horizon
    assert np.all(got[near] <= true[near] + 1e-9)  # never more room than there is
    assert np.all(got[near] >= true[near] - 2 * RES)  # at most a cell and a half less
    assert np.all(got[~near] >= horizon - 2 * RES)  # far ones read as "at least the horizon"
    assert cmap.clearance([[5.0, 5.0]])[0] == 0.0  # outside the grid


def test_sweep_finds_the_first_contact_and_its_cause():
    cmap = ClearanceMap(room(), SPEC)
    path = [[0.5, 0.5], [1.5, 0.5]]  # straight through the wall at x = 1.0
    sweep = sweep_footprint(cmap, path, radius=0.05)
    assert sweep.collides and sweep.cause == "occupied"
    # the disc first touches the wall face with its edge: centre about 0.05 m before it
    assert sweep.point[0] == pytest.approx(0.95, abs=2 * RES)
    assert sweep.clearance < 0 and sweep.start_clearance == pytest.approx(0.45, abs=0.3)
    clear = sweep_footprint(cmap, [[0.5, 0.5], [0.8, 0.5]], radius=0.05)
    assert not clear.collides and clear.index is None
    assert clear.clearance == pytest.approx(1.0 - 0.8 - 0.05, abs=2 * RES)
    assert clear.as_dict()["collides"] is False
    # unknown space ahead: a contact only when unknown counts
    foggy = ClearanceMap(room(wall_x=None, unknown_right_of=1.2), SPEC)
    path = [[0.5, 0.5], [1.5, 0.5]]
    assert sweep_footprint(foggy, path, 0.05).cause == "unknown"
    assert not sweep_footprint(foggy, path, 0.05, unknown_blocks=False).collides
    assert sweep_footprint(cmap, [[0.5, 0.5], [0.5, -0.5]], 0.05).collides  # the wall and beyond the grid
    assert sweep_footprint(cmap, [[1.9, 0.5], [2.5, 0.5]], 0.0).cause in ("occupied", "outside")
    with pytest.raises(ValueError):
        sweep_footprint(cmap, path, radius=-1.0)


def test_unknown_slivers_between_rays_are_closed():
    grid = room(wall_x=None)
    grid[:, 300:302] = UNKNOWN  # a 1 cm slit the rays of one scan left between them
    cmap = ClearanceMap(grid, SPEC)
    assert not sweep_footprint(cmap, [[1.0, 0.5], [2.0 - 0.2, 0.5]], 0.05).collides
    wide = room(wall_x=None)
    wide[:, 300:340] = UNKNOWN  # 20 cm of unseen space is a real hole in the map
    assert sweep_footprint(ClearanceMap(wide, SPEC), [[1.0, 0.5], [1.8, 0.5]], 0.05).cause == "unknown"


def test_densify_path_samples_every_step():
    pts = densify_path([[0, 0], [1, 0], [1, 1]], 0.1)
    assert np.allclose(pts[0], [0, 0]) and np.allclose(pts[-1], [1, 1])
    assert np.max(np.linalg.norm(np.diff(pts, axis=0), axis=1)) <= 0.1 + 1e-12


def test_free_space_paths_go_around_walls_and_not_through_narrow_gaps():
    # a wall with a 0.3 m gap near the top: the way from left to right goes through it
    grid = room(wall_x=1.0, gap=(0.6, 0.9))
    paths = FreeSpacePaths(grid, SPEC, (0.5, 0.2), margin=0.15, robot_radius=0.05)
    d = paths.distance_to([[1.5, 0.2]])[0]
    straight = 1.0
    detour = np.hypot(0.5, 0.55) * 2
    assert straight < d and d == pytest.approx(detour, rel=0.25)
    path = paths.path_to((1.5, 0.2))
    assert np.allclose(path[0], (0.5, 0.2), atol=0.02) and np.allclose(path[-1], (1.5, 0.2), atol=0.02)
    assert np.all(np.abs(path[np.abs(path[:, 0] - 1.0) < 0.02, 1] - 0.75) < 0.15)  # crosses in the gap
    # a gap narrower than the robot is no way through
    narrow = FreeSpacePaths(room(wall_x=1.0, gap=(0.6, 0.68)), SPEC, (0.5, 0.2), margin=0.15, robot_radius=0.05)
    assert not np.isfinite(narrow.distance_to([[1.5, 0.2]])[0])
    assert len(narrow.path_to((1.5, 0.2))) == 0


def test_tracker_without_rotation_is_the_thesis_pd():
    goals = np.column_stack((np.linspace(0.02, 0.4, 25), np.linspace(0.0, 0.1, 25)))
    tracker, follower = GoalTracker(goals, rotate=None), PDFollower()
    pose = np.array([0.0, 0.0, 0.3])
    for g in goals:
        assert not tracker.done
        a = tracker.command(pose)
        b = follower.command(pose, g)
        assert a == pytest.approx(b, abs=1e-12)
        tracker.advance()
        pose = pose + 0.1 * np.array([a[0] * np.cos(pose[2]), a[0] * np.sin(pose[2]), a[1]])
    assert tracker.done and tracker.ticks == 25


def test_tracker_turns_on_the_spot_and_the_goals_wait():
    goals = np.column_stack((np.linspace(-0.02, -0.4, 25), np.zeros(25)))  # a path behind the robot
    rotate = RotateToHeading(max_hold=4)
    tracker = GoalTracker(goals, rotate=rotate)
    v, w = tracker.command((0.0, 0.0, 0.0))
    assert v == 0.0 and abs(w) == pytest.approx(4.0) and tracker.rotating[0]
    tracker.advance()
    assert tracker.index[0] == 0 and tracker.held[0] == 1  # the goal waited
    for _ in range(3):
        tracker.command((0.0, 0.0, 0.0))
        tracker.advance()
    assert tracker.held[0] == 4 and tracker.index[0] == 0
    tracker.command((0.0, 0.0, 0.0))
    tracker.advance()
    assert tracker.index[0] == 1  # the hold budget is spent: the goals move on
    # facing the path: plain tracking
    ahead = GoalTracker(-goals, rotate=rotate)
    v, _ = ahead.command((0.0, 0.0, 0.0))
    assert v > 0 and not ahead.rotating[0]
    # near the end (every goal within the lookahead) it never turns on the spot
    close = GoalTracker(np.array([[-0.01, 0.0], [-0.02, 0.0]]), rotate=rotate)
    v, w = close.command((0.0, 0.0, 0.0))
    assert not close.rotating[0] and v > 0
    slow = GoalTracker(goals, rotate=RotateToHeading(turn_rate=1.0))
    assert abs(slow.command((0.0, 0.0, 0.0))[1]) == pytest.approx(1.0)


def test_tracker_batch_equals_single_sequences():
    rng = np.random.default_rng(4)
    goals = np.cumsum(rng.uniform(-0.03, 0.03, (5, 25, 2)), axis=1)
    poses = rng.uniform(-0.05, 0.05, (5, 3))
    batch = GoalTracker(goals, rotate=RotateToHeading())
    singles = [GoalTracker(g, rotate=RotateToHeading()) for g in goals]
    for _ in range(25 + RotateToHeading().max_hold):
        v, w = batch.command(poses)
        for i, t in enumerate(singles):
            if not t.done:
                assert t.command(poses[i]) == pytest.approx((v[i], w[i]), abs=1e-12)
                t.advance()
        batch.advance()
        poses = poses + 0.1 * np.column_stack((v * np.cos(poses[:, 2]), v * np.sin(poses[:, 2]), w))
    assert all(t.done for t in singles) and batch.done.all()
    with pytest.raises(ValueError):
        GoalTracker(np.zeros((0, 2)))
    with pytest.raises(ValueError):
        RotateToHeading(threshold=0.0)


def test_the_distance_tables_do_not_depend_on_opencvs_thread_count():
    # OpenCV's precise distance transform differs in the last bits between one thread (its
    # sequential path: a one-CPU machine) and two or more; the suite always takes the latter
    import cv2

    from trajslam_bench.planning.distance import distance_transform

    rng = np.random.default_rng(4)
    spec = GridSpec(0.0, 0.0, 0.005, 400, 300)
    grid = rng.choice(np.array([OCCUPIED, UNKNOWN, FREE], np.uint8), size=spec.shape, p=[0.01, 0.3, 0.69])
    free = (grid != OCCUPIED).view(np.uint8)
    before = cv2.getNumThreads()
    results = {}
    try:
        for threads in (1, 2, 4):
            cv2.setNumThreads(threads)
            raw = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            cmap = ClearanceMap(grid, spec)
            cmap.clearance(np.array([[1.0, 0.75]]))
            results[threads] = (raw, distance_transform(free), cmap.tables()[1].copy(),
                                cmap.tables(unknown=True)[1].copy(),
                                FreeSpacePaths(grid, spec, (1.0, 0.75), 0.1, 0.05).distance)
            assert cv2.getNumThreads() == threads  # left as it was
    finally:
        cv2.setNumThreads(before)
    assert not np.array_equal(results[1][0], results[2][0])  # what the suite works around
    assert np.array_equal(results[2][0], results[4][0])
    for threads in (1, 4):
        for ours, reference in zip(results[threads][1:], results[2][1:], strict=True):
            assert np.array_equal(ours, reference)
    assert np.array_equal(results[1][1], results[2][0])


def test_the_distances_are_the_exact_euclidean_ones_so_no_box_changes_them():
    """The transform rounds the exact distance once (checked here by brute force), so a
    clearance map's looked-up values do not depend on the box it computed them over: a
    map that starts from a small disc (``around``) answers as one that starts from a wide
    box, bit for bit, while transforming fewer cells."""
    from trajslam_bench.planning.distance import distance_transform

    rng = np.random.default_rng(11)
    spec = GridSpec(0.0, 0.0, 0.005, 480, 360)
    grid = rng.choice(np.array([OCCUPIED, UNKNOWN, FREE], np.uint8), size=spec.shape, p=[0.002, 0.2, 0.798])
    grid[100:104, 40:200] = OCCUPIED  # a wall among the scattered hits
    free = (grid != OCCUPIED).view(np.uint8)
    zeros = np.argwhere(free == 0)
    cells = np.argwhere(np.ones(spec.shape, bool))[rng.choice(spec.shape[0] * spec.shape[1], 20000, replace=False)]
    exact = np.empty(len(cells), np.float32)
    for a in range(0, len(cells), 2048):
        d2 = ((cells[a:a + 2048, None, :] - zeros[None]) ** 2).sum(axis=2).min(axis=1)
        exact[a:a + 2048] = np.sqrt(d2.astype(np.float32))  # one rounding of the exact distance
    np.testing.assert_array_equal(distance_transform(free)[cells[:, 0], cells[:, 1]], exact)

    points = rng.uniform((0.2, 0.2), (1.4, 1.0), (400, 2))
    wide = ClearanceMap(grid, spec)
    small = ClearanceMap(grid, spec, around=(0.8, 0.6, 0.2))
    for name in ("clearance", "unknown_clearance"):
        for batch in np.array_split(points, 7):  # queries that grow the small map's box
            np.testing.assert_array_equal(getattr(small, name)(batch), getattr(wide, name)(batch))
    box = ClearanceMap(grid, spec, around=(0.8, 0.6, 0.2))
    box.clearance(np.array([[0.8, 0.6]]))
    c0, r0, c1, r1 = box.region
    pad = int(np.ceil(0.3 / 0.005)) + 3 + 2
    side = 2 * 40 + 2 * pad  # the disc's square (0.4 m: 80 cells) and the pad, to a cell
    assert side <= c1 - c0 <= side + 2 and side <= r1 - r0 <= side + 2
    a0, b0, a1, b1 = wide.region
    assert (c1 - c0) * (r1 - r0) < 0.5 * (a1 - a0) * (b1 - b0)
    with pytest.raises(ValueError, match="around"):
        ClearanceMap(grid, spec, around=(0.0, 0.0, -1.0))
