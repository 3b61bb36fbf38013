"""PD path follower on a kinematic unicycle."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.control import PDFollower, PDGains
from trajslam_bench.planning import bezier_trajectory

DT = 0.1


def unicycle_step(pose, v, w, dt=DT, substeps=20) -> np.ndarray:
    """Exact-enough integration of x' = v cos th, y' = v sin th, th' = w over one tick."""
    x, y, th = pose
    h = dt / substeps
    for _ in range(substeps):
        x += v * np.cos(th) * h
        y += v * np.sin(th) * h
        th += w * h
    return np.array([x, y, th])


def follow(pose, goals, follower, settle_ticks=0):
    follower.reset()
    pose = np.asarray(pose, dtype=float)
    cmds = []
    for g in list(goals) + [goals[-1]] * settle_ticks:
        v, w = follower.command(pose, g)
        cmds.append((v, w))
        pose = unicycle_step(pose, v, w)
    return pose, np.array(cmds)


@pytest.mark.parametrize("action", [(0.0, 0.0, 0.0), (0.5, 0.3, -0.3), (0.3, -0.8, 0.6), (1.0, 1.0, 1.0)])
def test_follows_bezier_to_sensing_location(action):
    start = np.array([0.2, -0.1, 0.7])
    target = start[:2] + 0.4 * np.array([np.cos(1.2), np.sin(1.2)])
    tr = bezier_trajectory(start, target, action)
    follower = PDFollower()
    end, cmds = follow(start, tr.goals, follower)
    # One goal per tick: the P loop lags the moving goal, so after the 25 ticks the robot
    # is still short of the target (thesis 4.6 notes the same) ...
    assert np.linalg.norm(end[:2] - target) < 0.25
    # ... and a few ticks holding the last goal bring it within 5 mm.
    end, cmds = follow(start, tr.goals, follower, settle_ticks=15)
    assert np.linalg.norm(end[:2] - target) < 0.005
    assert np.all(np.abs(cmds[:, 0]) <= 0.5 + 1e-12) and np.all(np.abs(cmds[:, 1]) <= 4.0 + 1e-12)


def test_gentle_trajectory_tracks_closely():
    start = np.array([0.0, 0.0, 0.0])
    target = np.array([0.4, 0.0])
    tr = bezier_trajectory(start, target, (0.0, 0.0, 0.0))  # a straight line
    follower = PDFollower()
    end, cmds = follow(start, tr.goals, follower)
    assert np.linalg.norm(end[:2] - target) < 0.04
    assert abs(end[1]) < 1e-9 and np.all(cmds[:, 0] > 0)


def test_first_step_has_no_derivative_kick():
    f = PDFollower(max_v=10.0, max_w=100.0)  # no saturation: compare with the formulas
    pose, goal = (0.0, 0.0, 0.0), (0.3, 0.4)
    v, w = f.command(pose, goal)
    assert v == pytest.approx(2.75 * 0.5)
    assert w == pytest.approx(4.5 * np.arctan2(0.4, 0.3))
    # The second step adds the derivative of the error, not the error over dt.
    pose2 = (0.1, 0.0, 0.2)
    e2 = np.hypot(0.2, 0.4)
    phi1 = np.arctan2(0.4, 0.3)
    phi2 = np.arctan2(0.4, 0.2) - 0.2
    v2, w2 = f.command(pose2, goal)
    assert v2 == pytest.approx(2.75 * e2 + 0.15 * (e2 - 0.5) / DT)
    assert w2 == pytest.approx(4.5 * phi2 + 0.28 * (phi2 - phi1) / DT)
    # After reset the next command is pure P again.
    f.reset()
    v3, _ = f.command(pose2, goal)
    assert v3 == pytest.approx(2.75 * e2)


def test_saturation_limits():
    f = PDFollower(max_v=0.3, max_w=1.5)
    v, w = f.command((0.0, 0.0, 0.0), (10.0, 10.0))
    assert v == 0.3 and w == 1.5
    f.reset()
    v, w = f.command((0.0, 0.0, 0.0), (0.5, -0.5))
    assert w == -1.5
    # A large negative derivative term (the goal jumps back towards the robot) asks for
    # reverse: clipped to -max_v as well.
    f = PDFollower(max_v=0.05)
    f.command((0.0, 0.0, 0.0), (0.1, 0.0))
    v, _ = f.command((0.0, 0.0, 0.0), (0.01, 0.0))  # raw: 0.0275 - 0.135
    assert v == -0.05
    # Default limits are 0.5 m/s and 4 rad/s.
    g = PDFollower()
    assert g.command((0.0, 0.0, 0.0), (5.0, 0.0)) == (0.5, 0.0)


def test_heading_error_uses_target_y_and_wraps():
    f = PDFollower(gains=PDGains(kp_v=1.0, kd_v=0.0, kp_w=1.0, kd_w=0.0), max_w=100.0)
    # Robot at x = 5, goal straight above it: the thesis typo (target_y - R_x) would give
    # a heading error of -pi/2 instead of +pi/2.
    _, w = f.command((5.0, 0.0, 0.0), (5.0, 1.0))
    assert w == pytest.approx(np.pi / 2)
    # Across the +-pi seam: heading 3.1, goal direction -3.1 -> small positive error.
    f.reset()
    _, w = f.command((0.0, 0.0, 3.1), (np.cos(-3.1), np.sin(-3.1)))
    assert w == pytest.approx(2 * np.pi - 6.2, abs=1e-9)
    # The derivative does not see the seam either: crossing it between ticks is no kick.
    g = PDFollower(max_w=100.0)
    g.command((0.0, 0.0, 3.13), (np.cos(-3.13), np.sin(-3.13)))  # dPhi ~ +0.023
    _, w2 = g.command((0.0, 0.0, -3.13), (np.cos(3.13), np.sin(3.13)))  # dPhi ~ -0.023
    assert abs(w2) < 1.0


def test_heading_scaling_option():
    goal_behind = (-1.0, 0.0)
    plain = PDFollower()
    assert plain.command((0.0, 0.0, 0.0), goal_behind)[0] == 0.5  # the thesis drives on
    scaled = PDFollower(heading_scaling=True)
    v, w = scaled.command((0.0, 0.0, 0.0), goal_behind)
    assert v == 0.0 and abs(w) == 4.0
    scaled.reset()
    v, _ = scaled.command((0.0, 0.0, 0.0), (0.1, 0.1))
    assert v == pytest.approx(2.75 * np.hypot(0.1, 0.1) * np.cos(np.pi / 4))


def test_bad_input():
    f = PDFollower()
    with pytest.raises(ValueError):
        f.command((np.nan, 0.0, 0.0), (1.0, 0.0))
    with pytest.raises(ValueError):
        f.command((0.0, 0.0, 0.0), (1.0,))
    with pytest.raises(ValueError):
        PDFollower(dt=0.0)


def test_scalar_pd_law_is_the_array_law_bit_for_bit():
    from trajslam_bench.control.pd import pd_law, pd_law_scalar

    rng = np.random.default_rng(0)
    gains = PDGains()
    # errors beyond the saturation and heading differences past +-pi on purpose
    e, phi, pe, pphi = rng.uniform(-3, 3, (4, 2000)) * np.array([[1.0], [4.0], [1.0], [4.0]])
    v, w = pd_law(gains, e, phi, pe, pphi, 0.1, 0.22, 2.8)
    for i in range(len(e)):
        assert pd_law_scalar(gains, e[i], phi[i], pe[i], pphi[i], 0.1, 0.22, 2.8) == (v[i], w[i])


@pytest.mark.parametrize("rotate", [None, "default"])
def test_one_sequence_tracker_commands_as_the_batched_tracker_does(rotate):
    from trajslam_bench.control import GoalTracker, RotateToHeading

    rotate = RotateToHeading() if rotate else None
    rng = np.random.default_rng(1)
    for _ in range(30):
        goals = np.cumsum(rng.normal(0, 0.05, (25, 2)), axis=0) + 1.5
        one = GoalTracker(goals, rotate=rotate)
        both = GoalTracker(np.stack([goals, goals[::-1]]), rotate=rotate)
        pose = np.array([1.5, 1.5, rng.uniform(-np.pi, np.pi)])
        while not one.done:
            v, w = one.command(pose)
            vs, ws = both.command(np.stack([pose, pose]))
            assert (v, w) == (vs[0], ws[0])  # exactly, not approximately
            one.advance()
            both.advance()
            pose = pose + np.array([v * np.cos(pose[2]), v * np.sin(pose[2]), w]) * 0.1
        assert bool(both.done[0])
