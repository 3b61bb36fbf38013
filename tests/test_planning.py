"""Bezier and cubic trajectories, and the sensing-location action space."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.planning import (
    N_GOALS,
    NoValidSensingLocation,
    bezier_control_points,
    bezier_trajectory,
    cubic_coefficients,
    cubic_points,
    cubic_trajectory,
    cubic_velocities,
    goal_times,
    make_trajectory,
    sensing_location,
)

ANGLES = np.deg2rad(np.arange(-180, 180, 3.0))  # 120 rays, robot frame
MAX_RANGE = 0.6
MARGIN = 0.1


def de_casteljau(cp: np.ndarray, t: float) -> np.ndarray:
    pts = np.asarray(cp, dtype=float)
    while len(pts) > 1:
        pts = (1 - t) * pts[:-1] + t * pts[1:]
    return pts[0]


# ---------------------------------------------------------------- trajectories
def test_goal_times():
    t = goal_times(25)
    assert t.shape == (25,) and t[0] == pytest.approx(0.04) and t[-1] == 1.0
    assert np.allclose(np.diff(t), 0.04)
    with pytest.raises(ValueError):
        goal_times(0)


def test_bezier_control_points_follow_eq_4_14_to_4_17():
    pose = (0.3, -0.2, 0.9)
    target = (0.6, 0.1)
    cp = bezier_control_points(pose, target, (0.4, -0.6, 1.0))
    assert np.allclose(cp[0], pose[:2])
    assert np.allclose(cp[1], np.array(pose[:2]) + 0.2 * np.array([np.cos(0.9), np.sin(0.9)]))
    assert np.allclose(cp[2], [0.6 - 0.3, 0.1 + 0.5])
    assert np.allclose(cp[3], target)


def test_bezier_trajectory_discretisation_and_tangent():
    pose = (1.0, 2.0, -2.5)
    target = (1.3, 2.25)
    action = (0.8, 0.3, -0.7)
    tr = bezier_trajectory(pose, target, action)
    assert tr.kind == "bezier" and tr.goals.shape == (N_GOALS, 2)
    for k in (0, 7, 24):
        assert np.allclose(tr.goals[k], de_casteljau(tr.params, (k + 1) / 25))
    assert np.array_equal(tr.goals[-1], target)
    # Start tangent along the heading: the first goal lies ahead for a1 > 0.
    h = np.array([np.cos(-2.5), np.sin(-2.5)])
    eps = 1e-6
    tangent = (de_casteljau(tr.params, eps) - np.array(pose[:2])) / eps
    assert np.allclose(tangent / np.linalg.norm(tangent), h, atol=1e-5)
    assert np.linalg.norm(tangent) == pytest.approx(3 * 0.4, rel=1e-4)


def test_bezier_action_clipped_and_validated():
    pose, target = (0.0, 0.0, 0.0), (0.4, 0.0)
    a = bezier_trajectory(pose, target, (3.0, -7.0, 0.5))
    b = bezier_trajectory(pose, target, (1.0, -1.0, 0.5))
    assert np.array_equal(a.goals, b.goals)
    c = bezier_trajectory(pose, target, (0.5, 0.5, 0.5), action_scale=0.2)
    assert np.allclose(c.params[2], [0.5, 0.1])
    for bad in [(np.nan, 0, 0), (0, 0), (0, 0, 0, 0)]:
        with pytest.raises(ValueError):
            bezier_trajectory(pose, target, bad)
    with pytest.raises(ValueError):
        bezier_trajectory((0, np.nan, 0), target, (0, 0, 0))


def test_cubic_closed_form_matches_linear_solve():
    pose = (0.2, 0.4, 1.1)
    target = (-0.1, 0.7)
    action = (0.2, -0.4, 0.6)
    coef = cubic_coefficients(pose, target, action, speed_max=1.0)
    v0, psi, v1 = 0.6, -0.4 * np.pi, 0.8
    # Unknowns [a, b, c, d] per axis; rows: x(0), x'(0), x(1), x'(1).
    m = np.array([[0, 0, 0, 1], [0, 0, 1, 0], [1, 1, 1, 1], [3, 2, 1, 0]], dtype=float)
    for axis, (trig0, trig1) in enumerate(((np.cos, np.cos), (np.sin, np.sin))):
        rhs = [pose[axis], v0 * trig0(pose[2]), target[axis], v1 * trig1(psi)]
        assert np.allclose(coef[:, axis], np.linalg.solve(m, rhs))


def test_cubic_honours_endpoints_and_tangents():
    rng = np.random.default_rng(3)
    for _ in range(20):
        pose = (*rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi))
        target = rng.uniform(-1, 1, 2)
        action = rng.uniform(-1, 1, 3)
        tr = cubic_trajectory(pose, target, action, speed_max=0.8)
        coef = tr.params
        assert tr.goals.shape == (25, 2) and tr.kind == "cubic"
        assert np.allclose(cubic_points(coef, [0.0])[0], pose[:2])
        assert np.allclose(cubic_points(coef, [1.0])[0], target)
        assert np.allclose(tr.goals[-1], target) and np.allclose(tr.goals[0], cubic_points(coef, [0.04])[0])
        # Start tangent (finite difference, independent of cubic_velocities) is the heading
        # scaled by v0 >= 0; end tangent is (cos psi, sin psi) scaled by v1.
        v0 = 0.8 * (action[0] + 1) / 2
        v1 = 0.8 * (action[2] + 1) / 2
        psi = action[1] * np.pi
        eps = 1e-6
        d0 = (cubic_points(coef, [eps])[0] - cubic_points(coef, [0.0])[0]) / eps
        d1 = (cubic_points(coef, [1.0])[0] - cubic_points(coef, [1 - eps])[0]) / eps
        assert np.allclose(d0, v0 * np.array([np.cos(pose[2]), np.sin(pose[2])]), atol=1e-5)
        assert np.allclose(d1, v1 * np.array([np.cos(psi), np.sin(psi)]), atol=1e-5)
        assert np.allclose(cubic_velocities(coef, [0.0, 1.0]), [d0, d1], atol=1e-5)


def test_make_trajectory_dispatch():
    pose, target, action = (0.0, 0.0, 0.5), (0.3, 0.3), (0.1, 0.2, 0.3)
    assert np.array_equal(make_trajectory("bezier", pose, target, action).goals,
                          bezier_trajectory(pose, target, action).goals)
    assert np.array_equal(make_trajectory("cubic", pose, target, action, n_goals=10).goals,
                          cubic_trajectory(pose, target, action, n_goals=10).goals)
    with pytest.raises(ValueError):
        make_trajectory("spline", pose, target, action)
    with pytest.raises(ValueError):
        make_trajectory("cubic", pose, target, (np.nan, 0.0, 0.0))


# ---------------------------------------------------------------- sensing locations
def cast_boxes(pose, boxes, angles=ANGLES, max_range=MAX_RANGE) -> np.ndarray:
    """Ranges from ``pose`` to axis-aligned boxes ``(xmin, ymin, xmax, ymax)`` (slab method).

    A box containing the robot acts as the room: the ray hits its boundary from inside.
    """
    x, y, th = pose
    d = np.column_stack((np.cos(th + angles), np.sin(th + angles)))
    out = np.full(len(angles), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for (x0, y0, x1, y1) in boxes:
            tx = np.stack(((x0 - x) / d[:, 0], (x1 - x) / d[:, 0]))
            ty = np.stack(((y0 - y) / d[:, 1], (y1 - y) / d[:, 1]))
            t_near = np.maximum(np.nanmin(tx, 0), np.nanmin(ty, 0))
            t_far = np.minimum(np.nanmax(tx, 0), np.nanmax(ty, 0))
            inside = x0 < x < x1 and y0 < y < y1
            t = t_far if inside else np.where((t_near <= t_far) & (t_near >= 0), t_near, np.inf)
            out = np.minimum(out, t)
    return np.minimum(out, max_range)


def hit_points(pose, ranges, angles=ANGLES, max_range=MAX_RANGE) -> np.ndarray:
    hit = ranges < max_range - 1e-6
    a = pose[2] + angles[hit]
    return np.array(pose[:2]) + ranges[hit, None] * np.column_stack((np.cos(a), np.sin(a)))


def test_free_space_location_is_the_commanded_polar_point():
    pose = (1.0, -0.5, 0.7)
    loc = sensing_location(pose, (0.5, 0.0), ANGLES, np.full(120, MAX_RANGE))
    # angle 0.5 * pi relative to the heading, distance midway in [0.1, 0.5].
    assert loc.angle == pytest.approx(np.pi / 2) and loc.distance == pytest.approx(0.3)
    assert np.allclose(loc.position, [1.0 + 0.3 * np.cos(0.7 + np.pi / 2), -0.5 + 0.3 * np.sin(0.7 + np.pi / 2)])
    assert not loc.angle_snapped and not loc.distance_clipped
    full = sensing_location(pose, (0.0, 1.0), ANGLES, np.full(120, np.inf))
    assert full.distance == pytest.approx(0.5)


def test_wall_ahead_clips_distance():
    pose = (0.0, 0.0, 0.0)
    # Wall x = 0.3 across the whole front.
    ranges = cast_boxes(pose, [(0.3, -5.0, 5.0, 5.0)])
    loc = sensing_location(pose, (0.0, 1.0), ANGLES, ranges)
    assert loc.distance == pytest.approx(0.2) and loc.distance_clipped and not loc.angle_snapped
    assert loc.angle == 0.0


def test_neighbouring_hits_clip_more_than_own_ray():
    pose = (0.0, 0.0, 0.0)
    # A single post just off the heading ray: the heading ray itself sees nothing.
    ranges = np.full(120, MAX_RANGE)
    i = int(np.argmin(np.abs(ANGLES - np.deg2rad(6.0))))
    ranges[i] = 0.35
    loc = sensing_location(pose, (0.0, 1.0), ANGLES, ranges)
    post = 0.35 * np.array([np.cos(ANGLES[i]), np.sin(ANGLES[i])])
    assert np.linalg.norm(loc.position - post) >= MARGIN - 1e-12
    # The own-ray rule alone would allow 0.5 m, and so would the end point alone (0.5 m
    # ahead is 0.16 m from the post); the path would pass 0.04 m from it. It stops before.
    assert loc.distance_clipped and loc.distance < 0.3
    assert loc.distance == pytest.approx(0.35 * np.cos(ANGLES[i])
                                         - np.sqrt(MARGIN ** 2 - (0.35 * np.sin(ANGLES[i])) ** 2), abs=1e-6)


def test_invalid_angle_snaps_to_closest_valid_ray():
    pose = (0.0, 0.0, 1.0)
    ranges = np.full(120, MAX_RANGE)
    blocked = np.abs(ANGLES) <= np.deg2rad(30.0) + 1e-9
    ranges[blocked] = 0.05  # an obstacle hugging the front
    loc = sensing_location(pose, (0.0, 0.0), ANGLES, ranges)
    assert loc.angle_snapped
    # The closest valid ray is past the blocked sector and clear of its hits by the margin.
    assert np.abs(loc.angle) > np.deg2rad(30.0)
    pts = hit_points(pose, ranges)
    assert np.min(np.linalg.norm(pts - loc.position, axis=1)) >= MARGIN - 1e-12
    # No ray closer to the commanded angle has a clear point (brute force).
    closer = np.nonzero(np.abs(ANGLES) < np.abs(loc.angle) - 1e-9)[0]
    assert closer.size and not any(_ray_has_clear_point(pose, ranges, k) for k in closer)


def test_boxed_in_raises():
    with pytest.raises(NoValidSensingLocation):
        sensing_location((0, 0, 0), (0.3, 0.3), ANGLES, np.full(120, 0.08))
    with pytest.raises(ValueError):
        sensing_location((0, 0, 0), (np.nan, 0.3), ANGLES, np.full(120, 0.3))
    with pytest.raises(ValueError):
        sensing_location((0, 0, 0), (0.0, 0.3), ANGLES, np.r_[np.full(119, 0.3), np.nan])


def _clearance(pose, ranges, points) -> np.ndarray:
    """Distance from each world point ``(K, 2)`` to the nearest hit (inf without hits)."""
    pts = hit_points(pose, ranges)
    if not len(pts):
        return np.full(len(points), np.inf)
    return np.linalg.norm(np.asarray(points)[:, None, :] - pts[None, :, :], axis=2).min(axis=1)


COS_EXIT = np.cos(np.radians(60.0))


def _ray_clearance(pose, ranges, k, s) -> np.ndarray:
    """:func:`_clearance` at distances ``s`` along ray ``k``, from each hit's offset along and across the ray.

    ``|o + s u - h|^2 = (s - a)^2 + b^2`` with ``a``, ``b`` the hit's offset along and across
    ``u``: the same distances as the point-by-point norm, without a ``(K, N, 2)`` array
    (the random-scan tests call this for every ray of every boxed-in draw).
    """
    pts = hit_points(pose, ranges)
    if not len(pts):
        return np.full(len(s), np.inf)
    u = np.array([np.cos(pose[2] + ANGLES[k]), np.sin(pose[2] + ANGLES[k])])
    rel = pts - np.array(pose[:2])
    along = rel @ u
    across2 = (rel[:, 0] * u[1] - rel[:, 1] * u[0]) ** 2
    return np.sqrt(((np.asarray(s)[:, None] - along[None, :]) ** 2 + across2[None, :]).min(axis=1))


def _ray_has_clear_point(pose, ranges, k) -> bool:
    """Brute force: ray ``k`` reaches a point clear of all hits, leaving any margin zone at once.

    From inside the margin zone the clearance must grow at least at ``cos(60 deg)`` per
    metre until it reaches the margin (the exit rule); from outside any clear point counts.
    """
    reading = np.minimum(ranges, MAX_RANGE)
    diff = np.abs((ANGLES - ANGLES[k] + np.pi) % (2 * np.pi) - np.pi)
    hi = min(0.5, float(reading[diff < np.deg2rad(3.0) - 1e-9].min()) - MARGIN)
    if hi < 0:
        return False
    s = np.linspace(0, hi, 2000)
    c = _ray_clearance(pose, ranges, k, s)
    clear = c >= MARGIN + 1e-6
    if not clear.any():
        return False
    first = int(np.argmax(clear))
    return bool(first == 0 or np.all(c[:first] >= c[0] + s[:first] * COS_EXIT - 1e-6))


def _check_location(pose, loc, ranges):
    assert _clearance(pose, ranges, [loc.position])[0] >= MARGIN - 1e-9
    assert 0.0 <= loc.distance <= 0.5 + 1e-12
    start = np.array(pose[:2])
    assert np.isclose(np.linalg.norm(loc.position - start), loc.distance)
    # Along its own direction the location is margin inside the nearest rays' readings.
    diff = np.abs((ANGLES - loc.angle + np.pi) % (2 * np.pi) - np.pi)
    near = diff < np.deg2rad(3.0) - 1e-9
    assert loc.distance <= np.min(np.minimum(ranges[near], MAX_RANGE)) - MARGIN + 1e-9
    # Once clear of the start's margin zone, the straight path stays clear ...
    k = np.linspace(0, 1, 400)
    c = _clearance(pose, ranges, start + k[:, None] * (loc.position - start))
    clear = c >= MARGIN - 1e-9
    first = int(np.argmax(clear))
    assert clear[-1] and np.all(clear[first:])
    # ... and inside it the robot moves straight away from the hits (the exit rule).
    assert np.all(c[:first] >= c[0] + k[:first] * loc.distance * COS_EXIT - 1e-6)


def test_robot_next_to_a_wall_may_not_slide_along_it():
    # A thin wall 0.099 m to the left (y = 0.099 .. 0.119), from x = -0.3 to 0.5; the robot
    # faces along it. The straight-ahead direction keeps the clearance at 0.099: refused.
    pose = (0.0, 0.0, 0.0)
    ranges = cast_boxes(pose, [(-0.3, 0.099, 0.5, 0.119)])
    loc = sensing_location(pose, (0.0, 1.0), ANGLES, ranges)
    assert loc.angle_snapped and loc.angle <= -np.deg2rad(30.0) + 1e-9  # away from the wall, within 60 deg of its normal
    _check_location(pose, loc, ranges)
    # The old rule (start the clear stretch where the robot has backed out) took the wall's
    # far end: the path ran along its face.
    assert np.min(_clearance(pose, ranges, [loc.position])) >= MARGIN


def test_map_walls_missed_by_the_scan_clip_the_path():
    # Free scan, but the map knows a wall 0.3 m ahead (seen earlier, between beams now).
    pose = (0.0, 0.0, 0.0)
    ranges = np.full(120, MAX_RANGE)
    wall_x = 0.3

    def clearance(points):
        return np.abs(np.asarray(points)[:, 0] - wall_x)

    free = sensing_location(pose, (0.0, 1.0), ANGLES, ranges)
    assert free.distance == pytest.approx(0.5)
    loc = sensing_location(pose, (0.0, 1.0), ANGLES, ranges, clearance=clearance, map_tolerance=0.0)
    assert loc.distance_clipped and wall_x - loc.distance >= MARGIN - 1e-9
    assert wall_x - loc.distance < MARGIN + 0.003  # sampled every 2.5 mm
    # Inside the zone of a mapped wall only a way straight out of it is valid.
    near = sensing_location((0.2, 0.0, 0.0), (0.0, 1.0), ANGLES, ranges, clearance=clearance, map_tolerance=0.0)
    assert near.angle_snapped and abs(abs(near.angle) - np.pi) <= np.radians(60.0) + 1e-9


def test_safety_margin_is_measured_from_the_robot_edge():
    from trajslam_bench.planning.safety import SafetyConfig
    from trajslam_bench.world import ROBOT_RADIUS, RobotSpec

    safety = SafetyConfig()
    assert ROBOT_RADIUS == RobotSpec.default().radius == pytest.approx(0.05)  # read from mjcf/robot.xml
    assert safety.margin == pytest.approx(ROBOT_RADIUS + 0.1)
    pose = (0.0, 0.0, 0.0)
    ranges = cast_boxes(pose, [(0.3, -5.0, 5.0, 5.0)])
    loc = sensing_location(pose, (0.0, 1.0), ANGLES, ranges, margin=safety.margin)
    assert loc.distance == pytest.approx(0.3 - safety.margin)
    with pytest.raises(ValueError):
        SafetyConfig(clearance=-0.1)


def test_ray_clearance_matches_the_pointwise_distance():
    # The brute-force oracles above walk each ray with _ray_clearance: it must be _clearance.
    rng = np.random.default_rng(3)
    for _ in range(5):
        ranges = np.minimum(rng.uniform(0.05, 0.9, 120), MAX_RANGE)
        pose = (*rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi))
        s = np.linspace(0, 0.5, 200)
        for k in (0, 17, 60, 119):
            u = np.array([np.cos(pose[2] + ANGLES[k]), np.sin(pose[2] + ANGLES[k])])
            expected = _clearance(pose, ranges, np.array(pose[:2]) + s[:, None] * u)
            np.testing.assert_allclose(_ray_clearance(pose, ranges, k, s), expected, rtol=0, atol=1e-9)


def _no_location_exists(pose, ranges) -> bool:
    return not any(_ray_has_clear_point(pose, ranges, k) for k in range(len(ANGLES)))


@pytest.mark.slow
def test_random_rooms_never_within_margin_of_any_hit():
    rng = np.random.default_rng(7)
    checked = raised = 0
    for _ in range(150):
        w, h = rng.uniform(0.25, 1.5, 2)
        room = (0.0, 0.0, w, h)
        boxes = [room]
        for _ in range(rng.integers(0, 5)):
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
            sx, sy = rng.uniform(0.01, 0.2, 2)
            boxes.append((cx - sx, cy - sy, cx + sx, cy + sy))
        pose = (rng.uniform(0.02, w - 0.02), rng.uniform(0.02, h - 0.02), rng.uniform(-np.pi, np.pi))
        if any(b[0] < pose[0] < b[2] and b[1] < pose[1] < b[3] for b in boxes[1:]):
            continue  # robot inside an obstacle: not a physical scan
        ranges = cast_boxes(pose, boxes)
        action = rng.uniform(-1.2, 1.2, 2)
        try:
            loc = sensing_location(pose, action, ANGLES, ranges)
        except NoValidSensingLocation:
            raised += 1
            assert _no_location_exists(pose, ranges)
            continue
        checked += 1
        _check_location(pose, loc, ranges)
    assert checked > 100


@pytest.mark.slow
def test_random_noise_scans_never_within_margin_of_any_hit():
    rng = np.random.default_rng(11)
    for _ in range(150):
        ranges = rng.uniform(0.05, 0.9, 120)  # nothing lies inside the 0.05 m chassis
        ranges[rng.random(120) < 0.3] = MAX_RANGE
        ranges = np.minimum(ranges, MAX_RANGE)
        pose = (*rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi))
        try:
            loc = sensing_location(pose, rng.uniform(-1, 1, 2), ANGLES, ranges)
        except NoValidSensingLocation:
            assert _no_location_exists(pose, ranges)
            continue
        _check_location(pose, loc, ranges)
