"""The classic baselines on real worlds, filters and maps (``trajslam_bench.agents``)."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest

from trajslam_bench.world.robot import RobotSpec

from trajslam_bench.agents import high_level, low_level
from trajslam_bench.agents import DecisionContext, SensingConfig, Truth, agent_names, make_agent
from trajslam_bench.agents.frontier import coarsen, find_frontiers
from trajslam_bench.agents.high_level import FrontierExploration, polar_to_action
from trajslam_bench.agents.low_level import STRAIGHT, GreedyUncertainty
from trajslam_bench.estimation import EKFSLAM
from trajslam_bench.geometry import GridSpec, wrap_angle
from trajslam_bench.mapping import FREE, OCCUPIED, UNKNOWN, OccupancyGridMapper
from trajslam_bench.noise import get_profile
from trajslam_bench.planning import make_trajectory, sensing_location
from trajslam_bench.planning.collision import ClearanceMap
from trajslam_bench.planning.sensing import action_to_polar, prefetch_placements
from trajslam_bench.world import World

HIGH = ("random", "nearest-landmark", "frontier")
LOW = ("random", "shortest-path", "greedy-uncertainty")
FILTER = get_profile("calibrated")


# ---------------------------------------------------------------------- helpers
class Run:
    """A real world explored for a few ticks: world, filter, mapper and what was seen."""

    def __init__(self, scenario: str, seed: int, ticks: int) -> None:
        self.world = World(scenario)
        frame = self.world.reset(seed=seed)
        self.max_range = self.world.lidar_config.max_range
        self.ekf = EKFSLAM(frame.pose_true, noise=FILTER, dt=self.world.dt)
        self.spec = self.world.arena.grid_spec()
        self.mapper = OccupancyGridMapper(self.spec)
        self.discovered = np.zeros(len(self.world.arena.landmarks), bool)
        for z in frame.observations:
            self.ekf.observe(z)
        self.ekf.end_tick()
        self._sense(frame)
        for t in range(ticks):
            frame = self.world.step((0.15, 0.5 * np.sin(0.1 * t)))
            self.ekf.step_frame(frame)
            self._sense(frame)
            assert not frame.collided

    def _sense(self, frame) -> None:
        self.frame = frame
        self.mapper.update(self.ekf.pose, frame.scan_angles, frame.scan_ranges, self.max_range)
        self.discovered[frame.landmark_ids] = True

    def context(self, target=None, **changes) -> DecisionContext:
        f = self.frame
        ctx = DecisionContext(
            pose=self.ekf.pose, state=self.ekf.state, covariance=self.ekf.covariance, grid=self.mapper.grid.copy(),
            grid_spec=self.spec, scan_angles=f.scan_angles, scan_ranges=f.scan_ranges.copy(),
            sensing=SensingConfig(max_range=self.max_range), Q=self.ekf.control_noise, R=self.ekf.R,
            Cx=self.ekf.state_noise, dt=self.world.dt, slip=self.ekf.slip, odometry_scale=self.ekf.odometry_scale,
            target=target,
            truth=Truth(self.world.arena.landmarks.copy(), self.discovered.copy(), f.pose_true))
        return replace(ctx, **changes) if changes else ctx

    def low_context(self, action=(0.0, 1.0), **changes) -> DecisionContext:
        """A low-level context whose target is the sensing location of a high-level ``action``."""
        f = self.frame
        loc = sensing_location(self.ekf.pose, action, f.scan_angles, f.scan_ranges, max_range=self.max_range)
        return self.context(target=loc.position, **changes)


@pytest.fixture(scope="module")
def open_run() -> Run:
    """landmarks-15, seed 12: 20 ticks of a gentle S-curve."""
    return Run("landmarks-15", 12, 20)


@pytest.fixture(scope="module")
def wall_run() -> Run:
    """wall-1, seed 12: a few ticks near the start."""
    return Run("wall-1", 12, 10)


def synthetic_context(grid: np.ndarray, spec: GridSpec, pose, landmarks=np.zeros((0, 2))) -> DecisionContext:
    """A context around a hand-drawn grid (no world), with a tight filter estimate."""
    n = len(landmarks)
    state = np.concatenate([np.asarray(pose, float), np.asarray(landmarks, float).reshape(-1)])
    cov = np.diag(np.full(3 + 2 * n, 1e-4))
    angles = np.radians(3.0) * (np.arange(120) - 59.5)
    return DecisionContext(pose=np.asarray(pose, float), state=state, covariance=cov, grid=grid, grid_spec=spec,
                           scan_angles=angles, scan_ranges=np.full(120, 0.6), sensing=SensingConfig(),
                           Q=FILTER.Q, R=FILTER.R, Cx=FILTER.Cx, dt=0.1)


def room(size: float = 1.0, res: float = 0.005) -> tuple[np.ndarray, GridSpec]:
    """A square room: 2 px occupied walls, unknown inside."""
    spec = GridSpec(0.0, 0.0, res, int(round(size / res)), int(round(size / res)))
    grid = np.full(spec.shape, UNKNOWN, np.uint8)
    grid[:2, :] = grid[-2:, :] = grid[:, :2] = grid[:, -2:] = OCCUPIED
    return grid, spec


def world_angle(ctx: DecisionContext, action) -> float:
    """World-frame direction a high-level action points at."""
    return float(ctx.pose[2] + action_to_polar(action, ctx.sensing.d_min, ctx.sensing.d_max)[1])


# ---------------------------------------------------------------------- registry and contract
def test_registry_has_every_baseline_at_its_level():
    assert set(HIGH) <= set(agent_names("high"))
    assert set(LOW) <= set(agent_names("low"))
    for level, names in (("high", HIGH), ("low", LOW)):
        for name in names:
            agent = make_agent(level, name)
            assert agent.level == level and agent.name == name
            assert agent.action_dim == (2 if level == "high" else 3)


@pytest.mark.parametrize("level,name", [("high", n) for n in HIGH] + [("low", n) for n in LOW])
def test_every_agent_returns_a_bounded_reproducible_action(open_run, level, name):
    ctx = open_run.context() if level == "high" else open_run.low_context()
    agent = make_agent(level, name)
    runs = []
    for _ in range(2):
        agent.reset(7)
        runs.append([agent.act({}, ctx) for _ in range(3)])
    for a in runs[0]:
        assert a.shape == (agent.action_dim,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))


def test_polar_to_action_inverts_action_to_polar():
    rng = np.random.default_rng(0)
    s = SensingConfig(d_min=0.1, d_max=0.5)
    for _ in range(50):
        d, phi = rng.uniform(0.1, 0.5), rng.uniform(-np.pi, np.pi)
        d2, phi2 = action_to_polar(polar_to_action(d, phi, s), s.d_min, s.d_max)
        assert d2 == pytest.approx(d) and wrap_angle(phi2 - phi) == pytest.approx(0.0, abs=1e-12)
    # out of range distances clip; a degenerate range still gives a valid action
    assert polar_to_action(2.0, 0.0, s)[1] == 1.0 and polar_to_action(0.0, 0.0, s)[1] == -1.0
    assert np.all(np.abs(polar_to_action(0.3, 4.0, SensingConfig(d_min=0.3, d_max=0.3))) <= 1.0)


# ---------------------------------------------------------------------- nearest landmark
def test_nearest_landmark_points_at_the_closest_undiscovered_landmark(open_run):
    ctx = open_run.context()
    truth = ctx.truth
    assert truth.discovered.any() and not truth.discovered.all()
    agent = make_agent("high", "nearest-landmark")
    hidden = np.flatnonzero(~truth.discovered)
    dist = np.linalg.norm(truth.landmarks[hidden] - ctx.pose[:2], axis=1)
    expected = hidden[np.argmin(dist)]
    action = agent.act({}, ctx)
    assert agent.last_landmark == expected
    delta = truth.landmarks[expected] - ctx.pose[:2]
    assert wrap_angle(world_angle(ctx, action) - np.arctan2(delta[1], delta[0])) == pytest.approx(0.0, abs=1e-9)
    d, _ = action_to_polar(action, ctx.sensing.d_min, ctx.sensing.d_max)
    assert d == pytest.approx(np.clip(dist.min(), ctx.sensing.d_min, ctx.sensing.d_max))

    # once it counts as discovered, the next closest one is the target
    seen = truth.discovered.copy()
    seen[expected] = True
    agent.act({}, replace(ctx, truth=replace(truth, discovered=seen)))
    assert agent.last_landmark == hidden[np.argsort(dist)[1]]


def test_nearest_landmark_falls_back_to_random_and_needs_the_truth(open_run):
    ctx = open_run.context()
    agent = make_agent("high", "nearest-landmark")
    agent.reset(3)
    all_seen = replace(ctx, truth=replace(ctx.truth, discovered=np.ones_like(ctx.truth.discovered)))
    a = agent.act({}, all_seen)
    assert agent.last_landmark is None and np.all(np.abs(a) <= 1)
    with pytest.raises(ValueError, match="privileged"):
        agent.act({}, replace(ctx, truth=None))


# ---------------------------------------------------------------------- frontier
def test_frontier_after_mapping_the_left_half_points_right():
    grid, spec = room()
    grid[2:-2, 2:100] = FREE  # left half seen, right half unknown
    ctx = synthetic_context(grid, spec, (0.25, 0.5, np.pi / 2))  # facing +y: +x is to its right
    agent = FrontierExploration()
    action = agent.act({}, ctx)
    assert np.cos(world_angle(ctx, action)) > 0.95
    assert a_frontier_cell(grid, spec, agent.last_target)
    assert agent.last_target[0] == pytest.approx(0.5, abs=0.03)  # on the border, not inside the free part


def a_frontier_cell(grid: np.ndarray, spec: GridSpec, point, cell: float = 0.02) -> bool:
    """``point`` lies in a pooled cell with no free or occupied pixel, beside a free one."""
    coarse = coarsen(grid, spec, int(round(cell / spec.resolution)))
    c, r = coarse.spec.to_cell(point)
    near = coarse.free[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3]
    return bool(coarse.unknown[r, c] and near.any())


def test_frontier_without_frontiers_targets_nothing_known():
    grid, spec = room()
    grid[2:-2, 2:-2] = FREE  # everything seen
    ctx = synthetic_context(grid, spec, (0.5, 0.5, 0.0))
    assert find_frontiers(grid, spec) == []
    agent = FrontierExploration()
    agent.reset(0)
    action = agent.act({}, ctx)
    assert agent.last_target is None and np.all(np.abs(action) <= 1)
    # ray gaps and dotted walls are not frontiers: a real scan of a closed room has none
    mapper = OccupancyGridMapper(spec)
    angles = np.radians(3.0) * (np.arange(120) - 59.5)
    pose = np.array([0.5, 0.5, 0.3])
    ranges = np.array([min(0.6, *(((0.99 - pose[i]) if np.cos(a - i * np.pi / 2) > 0 else pose[i] - 0.01)
                                  / max(abs(np.cos(a - i * np.pi / 2)), 1e-9) for i in (0, 1)))
                       for a in pose[2] + angles])
    mapper.update(pose, angles, ranges, 0.6)
    assert all(fr.size < 0.6 for fr in find_frontiers(mapper.grid, spec))  # only the unseen corners remain


def test_frontier_on_a_real_map_targets_unknown_space_and_blacklists(open_run):
    ctx = open_run.context()
    agent = FrontierExploration()
    agent.reset(0)
    agent.act({}, ctx)
    first = agent.last_target
    assert first is not None and agent.last_frontiers
    assert a_frontier_cell(ctx.grid, ctx.grid_spec, first)
    # the same decision again: no progress towards the target -> it is blacklisted
    agent.act({}, ctx)
    assert len(agent.blacklist) == 1 and np.allclose(agent.blacklist[0], first)
    assert agent.last_target is None or np.linalg.norm(agent.last_target - first) >= agent.blacklist_radius
    agent.reset(0)
    assert len(agent.blacklist) == 0


def test_frontier_decision_on_the_full_grid_is_repeatable(open_run):
    """After a reset the same context gives the same decision (its speed: tests/benchmarks)."""
    ctx = open_run.context()
    assert ctx.grid.shape == (620, 620)
    agent = FrontierExploration()
    decisions = []
    for _ in range(3):
        agent.reset(0)
        decisions.append((np.asarray(agent.act({}, ctx)), agent.last_target))
    for action, target in decisions[1:]:
        np.testing.assert_array_equal(action, decisions[0][0])
        np.testing.assert_array_equal(target, decisions[0][1])


# ---------------------------------------------------------------------- low level
def test_shortest_path_is_the_straight_segment(open_run):
    ctx = open_run.low_context((0.3, 0.5))
    action = make_agent("low", "shortest-path").act({}, ctx)
    np.testing.assert_array_equal(action, STRAIGHT)
    goals = make_trajectory("bezier", ctx.pose, ctx.target, action, n_goals=ctx.n_goals).goals
    p1, p4 = ctx.pose[:2], ctx.target
    d = p4 - p1
    rel = goals - p1
    cross = d[0] * rel[:, 1] - d[1] * rel[:, 0]
    np.testing.assert_allclose(cross / np.linalg.norm(d), 0.0, atol=1e-12)
    s = rel @ d / (d @ d)
    assert np.all(np.diff(s) > 0) and s[0] > 0 and s[-1] == pytest.approx(1.0)


@pytest.mark.parametrize("angle", [0.0, 0.5, -0.6])
def test_greedy_uncertainty_beats_or_ties_the_straight_line(open_run, angle):
    ctx = open_run.low_context((angle, 1.0))
    agent = GreedyUncertainty()
    agent.reset(1)
    action = agent.act({}, ctx)
    np.testing.assert_array_equal(agent.last_candidates[0], STRAIGHT)
    assert len(agent.last_candidates) == 17
    # the choice minimises the decision cost (predicted uncertainty relative to the straight
    # line plus turning), and last_scores are the simulated uncertainties themselves
    chosen = agent.simulate(ctx, action)
    assert chosen == pytest.approx(agent.last_scores[agent.last_choice])
    assert agent.last_scores[0] == pytest.approx(agent.simulate(ctx, STRAIGHT))
    costs = agent.last_costs
    assert costs[agent.last_choice] == pytest.approx(np.min(costs)) and costs[agent.last_choice] <= costs[0]
    np.testing.assert_allclose(costs, agent.decision_costs(agent.last_scores, agent.last_turning))
    if agent.last_choice != 0:  # a curve must beat the straight line by the threshold
        assert costs[agent.last_choice] <= 1.0
    # the search re-uses the real filter: observing from a wider range gives more updates, less trace
    blind = replace(ctx, sensing=replace(ctx.sensing, max_range=1e-3))
    assert agent.simulate(ctx, STRAIGHT) < agent.simulate(blind, STRAIGHT)


def test_greedy_simulation_leaves_the_mean_alone(open_run):
    ctx = open_run.low_context((0.2, 1.0))
    agent = GreedyUncertainty(score="final")
    ekf = agent.scratch_filter(ctx)
    commands, poses = agent.rollout(ctx, agent.trajectory(ctx, STRAIGHT))
    final = agent.uncertainty(ctx, commands, poses, ekf)
    assert final == pytest.approx(ekf.trace_P)
    np.testing.assert_allclose(ekf.landmarks, ctx.landmarks, atol=1e-12)  # zero innovation
    np.testing.assert_allclose(ekf.pose, poses[-1], atol=1e-12)
    # the rollout drives to the sensing location
    assert np.linalg.norm(poses[-1, :2] - ctx.target) < 0.05


def test_greedy_uncertainty_avoids_occupied_cells(wall_run):
    base = wall_run.low_context((0.0, 1.0))
    agent = GreedyUncertainty(n_candidates=32)
    # an obstacle right beside the straight line: candidates bending into it must go
    grid = base.grid.copy()
    mid = 0.5 * (base.pose[:2] + base.target)
    d = (base.target - base.pose[:2]) / np.linalg.norm(base.target - base.pose[:2])
    normal = np.array([-d[1], d[0]])
    for side in (1.0, -1.0):
        centre = base.grid_spec.to_cell(mid + side * 0.22 * normal)
        grid[centre[1] - 4:centre[1] + 5, centre[0] - 4:centre[0] + 5] = OCCUPIED
    ctx = replace(base, grid=grid)
    for seed in range(3):
        agent.reset(seed)
        action = agent.act({}, ctx)
        blocked = ~np.isfinite(agent.last_scores)
        assert blocked.any() and not blocked.all()
        assert np.isfinite(agent.last_scores[agent.last_choice])
        goals = agent.trajectory(ctx, action)
        _, poses = agent.rollout(ctx, goals)
        for path in (agent.path_points(ctx, goals), agent.path_points(ctx, poses)):
            low, _ = agent.path_clearance(ctx, [path])
            assert low[0] >= ctx.safety.margin  # the suite's margin: robot radius + 0.1 m
        # a blocked candidate really passes near an occupied cell
        i = int(np.flatnonzero(blocked)[0])
        low, _ = agent.path_clearance(ctx, [agent.path_points(ctx, agent.trajectory(ctx, agent.last_candidates[i])),
                                            agent.path_points(ctx, agent.rollout(ctx, agent.trajectory(
                                                ctx, agent.last_candidates[i]))[1])])
        assert low.min() < ctx.safety.margin


def test_greedy_uncertainty_when_everything_is_blocked(open_run):
    ctx = open_run.low_context((0.0, 1.0))
    # boxed in: free only within 0.08 m of the robot, so every way out comes closer than 0.06 m
    spec = ctx.grid_spec
    cols, rows = np.meshgrid(np.arange(spec.width), np.arange(spec.height))
    centres = spec.to_world(np.stack([cols, rows], axis=-1))
    grid = np.where(np.linalg.norm(centres - ctx.pose[:2], axis=-1) < 0.08, FREE, OCCUPIED).astype(np.uint8)
    agent = GreedyUncertainty(n_candidates=4)
    agent.reset(0)
    action = agent.act({}, replace(ctx, grid=grid))
    assert np.all(np.isinf(agent.last_scores)) and np.all(np.abs(action) <= 1)
    np.testing.assert_array_equal(action, agent.last_candidates[np.argmax(agent.last_clearance)])
    with pytest.raises(ValueError, match="target"):
        agent.act({}, replace(ctx, target=None))


def test_greedy_rollout_is_the_closed_loop_follower_on_the_base(open_run):
    """The vectorised rollout drives exactly like the episode's tracker + wheel saturation + motion model."""
    from trajslam_bench.control import GoalTracker
    from trajslam_bench.estimation.models import motion_model

    ctx = open_run.low_context((0.8, 1.0))  # a target well off the heading: saturated turns
    assert ctx.rotate is not None  # the episode turns on the spot when the path heads away
    agent = GreedyUncertainty(n_candidates=6)
    agent.reset(2)
    goals = np.stack([agent.trajectory(ctx, a) for a in agent.candidates()])
    commands, poses, ticks = agent.rollout_many(ctx, goals)
    assert np.abs(commands[:, :, 1]).max() == pytest.approx(4.0)  # the episode follower's limit
    assert ticks.max() > goals.shape[1]  # some candidates wait for a turn on the spot
    robot = ctx.robot or RobotSpec.default()
    assert ctx.odometry_scale[1] != 1.0  # the filter's calibration moves the predicted robot
    for i, seq in enumerate(goals):
        pose = np.asarray(ctx.pose, float).copy()
        tracker = GoalTracker(seq, dt=ctx.dt, max_v=0.5, max_w=4.0, rotate=ctx.rotate)
        k = 0
        while not tracker.done:
            u = robot.body_velocity(robot.wheel_speeds(*tracker.command(pose)))
            tracker.advance()
            pose = motion_model(pose, u * ctx.odometry_scale, ctx.dt)
            np.testing.assert_allclose(commands[i, k], u, atol=1e-12)
            np.testing.assert_allclose(poses[i, k, :2], pose[:2], atol=1e-12)
            assert wrap_angle(poses[i, k, 2] - pose[2]) == pytest.approx(0.0, abs=1e-12)
            k += 1
        assert k == ticks[i]


def test_greedy_turning_costs_and_slip(open_run):
    ctx = open_run.low_context((0.6, 1.0))
    loopy = np.array([-1.0, 1.0, -1.0])
    plain, slip = GreedyUncertainty(slip=None), GreedyUncertainty()
    # turn-dependent yaw noise: more predicted uncertainty on a loop, and more than without it
    assert slip.simulate(ctx, loopy) > plain.simulate(ctx, loopy)
    # equal predicted uncertainty: the one that turns less wins; a curve needs the threshold
    agent = GreedyUncertainty(turn_cost=0.2, gain_threshold=0.02)
    costs = agent.decision_costs(np.array([10.0, 10.0, 9.9, 9.0, np.inf]), np.array([1.0, 0.5, 1.0, 1.0, 0.0]))
    np.testing.assert_allclose(costs[:4], [1.0, 1.0 - 0.1 + 0.02, 0.99 + 0.02, 0.9 + 0.02])
    assert costs[4] == np.inf
    # a blocked straight line: the best open candidate is the reference, with no threshold
    costs = agent.decision_costs(np.array([np.inf, 8.0, 4.0]), np.array([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(costs[1:], [2.0 - 0.2, 1.0])  # 8 / 4 less 0.2 for turning 1 rad less


def test_greedy_simulates_the_filter_noise_model_of_the_context(open_run):
    """``slip="filter"`` predicts with the context's Q and slip matrix, as the real filter
    does; the agent's own ``(base, per_rad_s)`` model gives the same numbers where it is the
    same model."""
    from trajslam_bench.estimation.models import motion_model

    q = np.diag([0.01, 0.004])
    ctx = open_run.low_context((0.6, 1.0), Q=q, slip=np.array([[0.0, 0.0], [0.0, 0.004 * 0.33]]),
                                odometry_scale=np.ones(2))
    loopy = np.array([-1.0, 1.0, -1.0])
    agent = GreedyUncertainty()
    commands, poses = agent.rollout(ctx, agent.trajectory(ctx, loopy))
    ekf = EKFSLAM(ctx.pose, noise=None, Q=q, R=ctx.R, Cx=ctx.Cx, slip=ctx.slip, dt=ctx.dt, motion="euler")
    ekf.set_state(ctx.state, ctx.covariance)
    for u, pose in zip(commands, poses):  # the rollout is the filter's mean: zero innovations
        ekf.predict(u)
        np.testing.assert_allclose(ekf.pose, pose, atol=1e-12)
    # the context's turn-rate noise makes a loop more uncertain than the constant Q does
    assert agent.simulate(ctx, loopy) > GreedyUncertainty(slip=None).simulate(ctx, loopy)
    # Q_ww (0.55 + 0.33 |w|) with Q_ww = 0.004 is Q_ww 0.0022 plus a slip of 0.00132 per rad/s
    same = replace(ctx, Q=np.diag([0.01, 0.004 * 0.55]))
    assert GreedyUncertainty().simulate(same, loopy) == pytest.approx(
        GreedyUncertainty(slip=(0.55, 0.33)).simulate(replace(ctx, slip=np.zeros((2, 2))), loopy), rel=1e-12)
    # the calibration moves the predicted robot by the corrected odometry
    scaled = replace(ctx, odometry_scale=np.array([1.0, 0.97]))
    c2, p2 = agent.rollout(scaled, agent.trajectory(scaled, loopy))
    pose = np.asarray(ctx.pose, float)
    for u, p in zip(c2, p2):
        pose = motion_model(pose, u * scaled.odometry_scale, ctx.dt)
        np.testing.assert_allclose(p[:2], pose[:2], atol=1e-12)


@pytest.mark.parametrize("slip, score", [("filter", "sum"), (None, "final"), ((0.55, 0.33), "sum")])
def test_greedy_compiled_simulation_is_the_filter_loop(open_run, wall_run, monkeypatch, slip, score):
    """The compiled rollout of the filter gives the scores, choices and final estimate of
    driving the real filter tick by tick (predict, then an update per expected landmark),
    to round-off: the predict's products are summed in scalars there, in BLAS here."""
    agent = GreedyUncertainty(slip=slip, score=score)
    contexts = [open_run.low_context((a, 1.0)) for a in (-0.6, 0.2, 0.9)] + [wall_run.low_context((0.0, 1.0))]
    compiled, final = [], []
    for ctx in contexts:
        agent.reset(3)
        compiled.append((agent.act({}, ctx), agent.last_scores.copy()))
        commands, poses = agent.rollout(ctx, agent.trajectory(ctx, np.array([0.4, -0.7, 0.5])))
        ekf = agent.scratch_filter(ctx)
        final.append((agent.uncertainty(ctx, commands, poses, ekf), ekf.state, ekf.covariance))
    monkeypatch.setattr(GreedyUncertainty, "_compiled_trace", lambda self, *args: None)
    for ctx, (action, scores), (score_c, x_c, p_c) in zip(contexts, compiled, final, strict=True):
        agent.reset(3)
        np.testing.assert_array_equal(agent.act({}, ctx), action)
        np.testing.assert_allclose(agent.last_scores, scores, rtol=1e-13)
        assert np.isfinite(scores).sum() >= 2  # candidates were really simulated
        commands, poses = agent.rollout(ctx, agent.trajectory(ctx, np.array([0.4, -0.7, 0.5])))
        ekf = agent.scratch_filter(ctx)
        assert agent.uncertainty(ctx, commands, poses, ekf) == pytest.approx(score_c, rel=1e-13)
        np.testing.assert_allclose(ekf.state, x_c, rtol=0, atol=1e-13)
        np.testing.assert_allclose(ekf.covariance, p_c, rtol=1e-11, atol=1e-18)


def test_greedy_options_validate():
    for bad in ((0.5, -1.0), "context", (1.0,), ("a", "b")):
        with pytest.raises(ValueError, match="slip"):
            GreedyUncertainty(slip=bad)
    with pytest.raises(ValueError):
        GreedyUncertainty(turn_cost=-0.1)
    with pytest.raises(ValueError):
        GreedyUncertainty(max_w=0.0)
    with pytest.raises(ValueError):
        GreedyUncertainty(motion="teleport")
    with pytest.raises(ValueError):
        GreedyUncertainty(score="max")
    with pytest.raises(ValueError):
        GreedyUncertainty(update_stride=0)
    assert high_level.__all__ and low_level.__all__


def _with_map(ctx: DecisionContext) -> DecisionContext:
    return replace(ctx, clearance_map=ClearanceMap(ctx.grid, ctx.grid_spec), placement_cache={})


FAN = [np.array([a0, a1]) for a0 in np.linspace(-1, 1, 16, endpoint=False) for a1 in (1.0, -0.3)]


@pytest.mark.parametrize("which", ["open_run", "wall_run"])
def test_prefetched_placements_are_the_placements_made_one_by_one(which, request):
    run = request.getfixturevalue(which)
    # a map that holds walls the scan does not see: the map check clips some directions
    grid = run.mapper.grid.copy()
    c, r = run.spec.to_cell(np.asarray(run.ekf.pose)[:2])
    grid[r + 50, :] = OCCUPIED
    grid[:, c - 50] = OCCUPIED
    alone, batched = _with_map(run.context(grid=grid)), _with_map(run.context(grid=grid))
    prefetch_placements(batched.pose, FAN, batched.scan_angles, batched.scan_ranges, batched.sensing, batched.safety,
                        batched.clearance_map, batched.placement_cache)
    assert sum(isinstance(k, float) for k in batched.placement_cache) == 16  # one entry per direction
    clipped = 0
    for action in FAN:
        a, b = alone.sensing_location(action), batched.sensing_location(action)
        assert np.array_equal(a.position, b.position) and (a.distance, a.angle) == (b.distance, b.angle)
        clipped += a.distance_clipped
    assert clipped > 0  # the walls did clip: the comparison is not between free directions only
    # and both equal a placement without any cache
    for action in FAN[:4]:
        fresh = replace(alone, placement_cache={}).sensing_location(action)
        assert np.array_equal(fresh.position, alone.sensing_location(action).position)


def test_a_context_pickles_without_a_second_copy_of_the_clearance_map(open_run):
    ctx = _with_map(open_run.context())
    before = ctx.sensing_location((0.2, 0.5))
    cache_bytes = len(pickle.dumps(ctx.placement_cache))
    assert cache_bytes < 2000  # the directions' stretches, not the map's tables or grid
    again = pickle.loads(pickle.dumps(ctx))
    assert np.array_equal(again.sensing_location((0.2, 0.5)).position, before.position)
