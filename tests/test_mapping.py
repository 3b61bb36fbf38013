"""Occupancy-grid mapper and map quality, on an analytic square room with real cv2."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from trajslam_bench.geometry import GridSpec
from trajslam_bench.mapping import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    OccupancyGridMapper,
    kernels,
    map_quality,
    to_float_view,
)

RES = 0.005
MAX_RANGE = 0.6
ROOM = (0.0, 0.0, 1.0, 1.0)  # xmin, ymin, xmax, ymax
ANGLES = np.deg2rad(np.arange(-180, 180, 3.0))  # 120 rays, robot frame


def room_segments(room=ROOM) -> np.ndarray:
    x0, y0, x1, y1 = room
    c = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return np.stack((c, np.roll(c, -1, axis=0)), axis=1)  # (4, 2, 2)


def cast_scan(pose, segments, angles=ANGLES, max_range=MAX_RANGE) -> np.ndarray:
    """Exact ray-segment intersection: ranges of each ray, ``max_range`` when nothing is hit."""
    x, y, th = pose
    d = np.column_stack((np.cos(th + angles), np.sin(th + angles)))  # (N, 2)
    a, b = segments[:, 0], segments[:, 1]  # (M, 2)
    e = b - a
    # Solve p + t d = a + s e for every ray/segment pair.
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    w = a[None, :, :] - np.array([x, y])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / denom
        s = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / denom
    ok = (np.abs(denom) > 1e-12) & (t >= 0) & (s >= 0) & (s <= 1)
    t = np.where(ok, t, np.inf).min(axis=1)
    return np.minimum(t, max_range)


@pytest.fixture
def spec() -> GridSpec:
    return GridSpec.covering(*ROOM, resolution=RES, margin=0.05)


def ground_truth(spec: GridSpec, room=ROOM) -> np.ndarray:
    """0 outside the room (walls and beyond), 255 inside, judged at cell centres."""
    cols, rows = np.meshgrid(np.arange(spec.width), np.arange(spec.height))
    xy = spec.to_world(np.stack((cols, rows), axis=-1))
    x0, y0, x1, y1 = room
    inside = (xy[..., 0] > x0) & (xy[..., 0] < x1) & (xy[..., 1] > y0) & (xy[..., 1] < y1)
    return np.where(inside, FREE, OCCUPIED).astype(np.uint8)


POSES = [(0.5, 0.5, 0.0), (0.3, 0.3, 0.8), (0.7, 0.3, 2.0), (0.7, 0.7, -2.5), (0.3, 0.7, -1.0)]


def test_room_walls_occupied_floor_free(spec):
    mapper = OccupancyGridMapper(spec)
    segs = room_segments()
    for pose in POSES:
        mapper.update(pose, ANGLES, cast_scan(pose, segs), MAX_RANGE)
    q = map_quality(mapper.grid, ground_truth(spec), spec)
    assert q["free_accuracy"] > 0.995
    assert q["occupied_accuracy"] > 0.99
    assert q["accuracy"] > 0.99
    # Five 0.6 m scans cover most of the 1 m^2 room.
    assert 0.6 < q["explored_area_m2"] < 1.0
    assert 0.6 < q["explored_share"] <= 1.0

    # Every wall hit is occupied at its own cell.
    for pose in POSES:
        r = cast_scan(pose, segs)
        hit = r < MAX_RANGE - 1e-6
        assert hit.any() and (~hit).any()  # the scans mix hits and no-hit rays
        pts = np.array(pose[:2]) + r[hit, None] * np.column_stack(
            (np.cos(pose[2] + ANGLES[hit]), np.sin(pose[2] + ANGLES[hit])))
        cells = spec.to_cell(pts)
        assert np.all(mapper.grid[cells[:, 1], cells[:, 0]] == OCCUPIED)

    # Open floor around each pose is free; far outside the room it is still unknown.
    for pose in POSES:
        c, r = spec.to_cell(pose[:2])
        assert mapper.grid[r, c] == FREE
        med = mapper.median_view()
        assert np.all(med[r - 2:r + 3, c - 2:c + 3] == FREE)
    assert mapper.grid[0, 0] == UNKNOWN
    assert set(np.unique(mapper.grid)) <= {OCCUPIED, UNKNOWN, FREE}


def test_no_hit_rays_are_free_to_max_range(spec):
    mapper = OccupancyGridMapper(spec)
    pose = (0.3, 0.502, 0.0)
    mapper.update(pose, ANGLES, np.full(ANGLES.shape, np.inf), MAX_RANGE)
    assert not mapper.occupied.any()
    # Along the heading ray: free up to the max range, unknown beyond it.
    for dist, expected in ((0.3, FREE), (0.595, FREE), (0.61, UNKNOWN), (0.65, UNKNOWN)):
        c, r = spec.to_cell((0.3 + dist, 0.502))
        assert mapper.grid[r, c] == expected


def test_occupied_is_binding(spec):
    mapper = OccupancyGridMapper(spec)
    # A thin obstacle seen once, 0.2 m straight ahead of a robot at (0.3, 0.5).
    mapper.update((0.3, 0.5, 0.0), np.array([0.0]), np.array([0.2]), MAX_RANGE)
    c, r = spec.to_cell((0.5, 0.5))
    assert mapper.grid[r, c] == OCCUPIED
    # Later a ray from below passes straight through it without a hit.
    for _ in range(3):
        mapper.update((0.5, 0.2, np.pi / 2), np.array([0.0]), np.array([MAX_RANGE]), MAX_RANGE)
    assert mapper.grid[r, c] == OCCUPIED
    # The ray did pass: the cells just before and after the obstacle along it are free.
    for y in (0.49, 0.52):
        cc, rr = spec.to_cell((0.5, y))
        assert mapper.grid[rr, cc] == FREE


def test_hits_are_two_pixels_wide(spec):
    mapper = OccupancyGridMapper(spec)
    mapper.update((0.5, 0.5, 0.0), np.array([0.0]), np.array([0.25]), MAX_RANGE)
    assert mapper.occupied.sum() == 4  # a 2 x 2 block
    rows, cols = np.nonzero(mapper.occupied)
    assert np.ptp(rows) == 1 and np.ptp(cols) == 1
    # The block is centred on the hit point (0.75, 0.5) in continuous cell coordinates.
    hit_c = (np.array([0.75, 0.5]) - (spec.x0, spec.y0)) / RES
    assert np.allclose([cols.mean() + 0.5, rows.mean() + 0.5], hit_c, atol=0.5)


def test_backends_agree(spec):
    mappers = [OccupancyGridMapper(spec, backend=b) for b in ("kernel", "polylines", "lines")]
    # the poses in the room, and one near the grid's edge whose rays leave it (clipped)
    for pose in [*POSES, (spec.x0 + 0.02, 0.5, 2.5)]:
        r = cast_scan(pose, room_segments())
        for m in mappers:
            m.update(pose, ANGLES, r, MAX_RANGE)
    for m in mappers[1:]:
        assert np.array_equal(mappers[0].grid, m.grid) and np.array_equal(mappers[0].occupied, m.occupied)


def test_unknown_backend_is_refused(spec):
    with pytest.raises(ValueError, match="backend"):
        OccupancyGridMapper(spec, backend="bresenham")


@pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba is not installed")
def test_kernel_draws_opencvs_lines_pixel_for_pixel():
    """Every end point of a grid from three origins (all octants, the axes, the diagonals)."""
    h, w = 41, 53
    for sx, sy in ((20, 17), (0, 0), (52, 3)):
        for ex in range(w):
            for ey in range(h):
                ref = np.full((h, w), UNKNOWN, np.uint8)
                cv2.line(ref, (sx, sy), (ex, ey), FREE, 1, cv2.LINE_8)
                grid = np.full((h, w), UNKNOWN, np.uint8)
                keep = np.full((h, w), 255, np.uint8)
                # continuous coordinates anywhere inside the cells
                kernels.draw_scan(grid, keep, sx + 0.3, sy + 0.9, np.array([[ex + 0.5, ey + 0.01]]),
                                  np.zeros(1, bool), 2)
                assert np.array_equal(grid, ref), (sx, sy, ex, ey)


@pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba is not installed")
def test_kernel_clips_as_opencv_clips():
    """``clip_line`` against ``cv2.clipLine``, and whole scans from on, near and off the grid."""
    rng = np.random.default_rng(1)
    for _ in range(20000):
        x1, y1, x2, y2 = (int(v) for v in rng.integers(-60, 100, 4))
        inside, p1, p2 = cv2.clipLine((0, 0, 37, 29), (x1, y1), (x2, y2))
        ours = kernels.clip_line(37, 29, x1, y1, x2, y2)
        assert ours[0] == inside and (not inside or ours[1:] == (*p1, *p2)), (x1, y1, x2, y2)
    spec = GridSpec(0.0, 0.0, 0.005, 120, 90)
    for _ in range(200):
        a, b = OccupancyGridMapper(spec, backend="kernel"), OccupancyGridMapper(spec, backend="polylines")
        for _ in range(3):
            pose = (rng.uniform(-0.4, 1.0), rng.uniform(-0.4, 0.85), rng.uniform(-4, 4))
            max_range = float(rng.choice([0.6, 2.0]))
            ranges = np.where(rng.random(120) < 0.3, max_range, rng.uniform(0, max_range, 120))
            a.update(pose, ANGLES, ranges, max_range)
            b.update(pose, ANGLES, ranges, max_range)
        assert np.array_equal(a.grid, b.grid) and np.array_equal(a.occupied, b.occupied)


@pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba is not installed")
def test_kernel_scans_equal_polylines_and_the_binding_mask():
    """Random fans over a grid with earlier obstacles: free rays, the AND with the mask, hits."""
    rng = np.random.default_rng(0)
    h, w = 90, 70
    for _ in range(300):
        grid = np.full((h, w), UNKNOWN, np.uint8)
        keep = np.full((h, w), 255, np.uint8)
        blocked = rng.random((h, w)) < 0.02  # obstacles already on the map
        grid[blocked], keep[blocked] = OCCUPIED, 0
        n = int(rng.integers(1, 40))
        start = rng.uniform(0, (w, h))
        ends = np.clip(start + rng.uniform(-60, 60, (n, 2)), 0, (w - 1e-9, h - 1e-9))
        hit = rng.random(n) < 0.5
        ref, ref_keep = grid.copy(), keep.copy()
        segs = np.empty((n, 2, 2), np.int32)
        segs[:, 0], segs[:, 1] = np.floor(start), np.floor(ends)
        cv2.polylines(ref, segs, False, FREE, 1, cv2.LINE_8)
        cv2.bitwise_and(ref, ref_keep, dst=ref)
        first = np.floor(ends[hit] - 0.5).astype(int)
        for c, r in first:
            ref[max(r, 0):r + 2, max(c, 0):c + 2] = OCCUPIED
            ref_keep[max(r, 0):r + 2, max(c, 0):c + 2] = 0
        kernels.draw_scan(grid, keep, *start.tolist(), ends, hit, 2)
        assert np.array_equal(grid, ref) and np.array_equal(keep, ref_keep)


def test_rays_leaving_the_grid_are_clipped(spec):
    mapper = OccupancyGridMapper(spec)
    # Robot at the grid's corner, long rays: most of the fan lies outside.
    mapper.update((spec.x0 + 0.01, spec.y0 + 0.01, 0.0), ANGLES, np.full(120, 5.0), 5.0)
    assert (mapper.grid == FREE).sum() > 1000
    # The heading ray runs along row 2 to the far side of the grid.
    assert np.all(mapper.grid[2, 2:] == FREE)
    # Robot far away, hits off-grid: nothing drawn, nothing raised.
    before = mapper.grid.copy()
    mapper.update((1e7, -1e7, 0.3), ANGLES, np.full(120, 0.3), MAX_RANGE)
    assert np.array_equal(before, mapper.grid)
    # Robot outside, rays crossing into the grid: drawn.
    mapper.reset()
    mapper.update((spec.x0 - 0.2, 0.5, 0.0), np.array([0.0]), np.array([0.5]), MAX_RANGE)
    assert (mapper.grid == FREE).sum() > 50
    assert mapper.occupied.sum() == 4


@pytest.mark.parametrize("pose,ranges", [
    ((np.nan, 0.5, 0.0), np.full(120, 0.3)),
    ((0.5, 0.5, np.inf), np.full(120, 0.3)),
    ((0.5, 0.5, 0.0), np.r_[np.full(119, 0.3), np.nan]),
    ((0.5, 0.5, 0.0), np.r_[np.full(119, 0.3), -0.1]),
    ((0.5, 0.5, 0.0), np.full(119, 0.3)),
])
def test_bad_input_raises(spec, pose, ranges):
    mapper = OccupancyGridMapper(spec)
    with pytest.raises(ValueError):
        mapper.update(pose, ANGLES, ranges, MAX_RANGE)
    assert np.all(mapper.grid == UNKNOWN)


def test_float_view_and_median(spec):
    mapper = OccupancyGridMapper(spec)
    mapper.update((0.5, 0.5, 0.0), ANGLES, cast_scan((0.5, 0.5, 0.0), room_segments()), MAX_RANGE)
    f = mapper.float_view()
    assert f.dtype == np.float32 and set(np.unique(f)) == {0.0, 0.5, 1.0}
    assert np.array_equal(to_float_view(mapper.grid) == 0.5, mapper.grid == UNKNOWN)
    # A lone grey pixel in free space and a lone black speck both vanish under the median.
    c, r = spec.to_cell((0.5, 0.5))
    mapper.grid[r + 5, c + 5] = UNKNOWN
    mapper.grid[r - 5, c - 5] = OCCUPIED
    med = mapper.median_view()
    assert med.dtype == np.uint8 and med.shape == spec.shape
    assert med[r + 5, c + 5] == FREE and med[r - 5, c - 5] == FREE


def test_policy_views_shape_and_orientation(spec):
    mapper = OccupancyGridMapper(spec)
    # A wall segment 0.2 m in front of a robot heading +y (pi/2).
    pose = (0.5, 0.5, np.pi / 2)
    wall = np.array([[[0.3, 0.7], [0.7, 0.7]]])
    mapper.update(pose, ANGLES, cast_scan(pose, wall), MAX_RANGE)
    ego = mapper.policy_view(pose, size=72)
    assert ego.shape == (72, 72) and ego.dtype == np.uint8
    dark = ego < 64
    rows, cols = np.nonzero(dark)
    assert dark.sum() > 10
    # Heading points up: the wall ahead is in the top half, 0.2 m = 10 view px above centre.
    assert np.all(rows < 36) and abs(np.median(rows) - (35.5 - 10)) <= 2
    # Turning the robot left by 90 deg puts the same wall on its right (high columns).
    ego_r = mapper.policy_view((0.5, 0.5, np.pi), size=72)
    rows_r, cols_r = np.nonzero(ego_r < 64)
    assert np.all(cols_r > 36) and abs(np.median(rows_r) - 35.5) <= 2
    # Beyond the grid reads unknown: at the grid's (x0, y0) corner facing +x, only the
    # ahead-left quarter of the window (top-left of the view) lies on the grid.
    corner = mapper.egocentric_view((spec.x0, spec.y0, 0.0), blur=False)
    assert corner[0, 0] != UNKNOWN
    assert corner[0, -1] == corner[-1, 0] == corner[-1, -1] == UNKNOWN

    arena = mapper.policy_view(mode="arena", size=72)
    assert arena.shape == (72, 72) and arena.dtype == np.uint8
    with pytest.raises(ValueError):
        mapper.policy_view(None)


def test_policy_view_keeps_isolated_hits_the_median_erases(spec):
    mapper = OccupancyGridMapper(spec)
    pose = (0.5, 0.5, 0.0)
    # One far hit: a lone 2 x 2 block that a 3x3 median removes (4 dark pixels of 9).
    mapper.update(pose, ANGLES, np.where(ANGLES == 0.0, 0.45, np.inf), MAX_RANGE)
    assert mapper.occupied.sum() == 4
    assert not np.any(mapper.median_view() == OCCUPIED)
    assert not np.any(mapper.policy_view(pose, keep_walls=False) < 64)
    ego = mapper.policy_view(pose)
    rows, cols = np.nonzero(ego == OCCUPIED)
    # 0.45 m ahead = 22.5 view px above the centre (2 cm per view px).
    assert rows.size >= 1 and np.all(np.abs(rows - (35.5 - 22.5)) <= 1.5)
    assert np.all(np.abs(cols - 35.5) <= 1.5)
    assert np.any(mapper.policy_view(mode="arena") == OCCUPIED)


def test_unrotated_window_is_a_crop(spec):
    mapper = OccupancyGridMapper(spec)
    mapper.update((0.5, 0.5, 0.4), ANGLES, cast_scan((0.5, 0.5, 0.4), room_segments()), MAX_RANGE)
    c, r = 100, 90
    pose = (spec.x0 + c * RES, spec.y0 + r * RES, 1.0)  # on a cell corner: integer shifts
    view = mapper.egocentric_view(pose, size=72, window_m=72 * RES, rotate=False, blur=False)
    assert np.array_equal(view, mapper.grid[r - 36:r + 36, c - 36:c + 36])


def test_quality_tolerance_and_counts():
    gt = np.full((20, 20), FREE, np.uint8)
    gt[:, 10] = OCCUPIED  # a one-pixel wall at column 10
    mapped = np.full((20, 20), UNKNOWN, np.uint8)
    mapped[:, 2:8] = FREE  # 120 free, all correct
    mapped[5, 12] = OCCUPIED  # 2 px beside the wall
    mapped[5, 15] = OCCUPIED  # 5 px away: wrong
    mapped[6, 10] = FREE  # free on the wall: wrong
    q = map_quality(mapped, gt, 0.01, occupied_tolerance_px=2)
    assert q["known_cells"] == 123
    assert q["occupied_accuracy"] == pytest.approx(0.5)
    assert q["free_accuracy"] == pytest.approx(120 / 121)
    assert q["accuracy"] == pytest.approx(121 / 123)
    assert q["explored_area_m2"] == pytest.approx(121 * 1e-4)
    assert q["explored_share"] == pytest.approx(120 / 380)
    assert map_quality(mapped, gt, 0.01, occupied_tolerance_px=0)["occupied_accuracy"] == 0.0
    with pytest.raises(ValueError):
        map_quality(mapped, gt[:, :19], 0.01)


def test_mapper_on_the_real_world_matches_ground_truth():
    """Scans of the MuJoCo LIDAR drawn at the true pose: walls occupied, open floor free."""
    from trajslam_bench.mapping import map_quality
    from trajslam_bench.world import World

    world = World("walls-15", noise="noiseless")
    frame = world.reset(seed=12)
    spec = world.arena.grid_spec()
    mapper = OccupancyGridMapper(spec)
    for k in range(60):
        mapper.update(frame.pose_true, frame.scan_angles, frame.scan_ranges, 0.6)
        frame = world.step((0.12, 0.6 * np.sin(k / 8)))
    quality = map_quality(mapper.grid, world.arena.ground_truth_grid(spec), spec)
    assert quality["free_accuracy"] > 0.99
    assert quality["occupied_accuracy"] > 0.9
    assert quality["explored_area_m2"] > 0.3
