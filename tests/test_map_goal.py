"""A goal on the map as the high-level action: geometry, planning on real episodes, training and loading."""

from __future__ import annotations

import json

import numpy as np
import pytest

from trajslam_bench.agents.map_goal import goal_point, goal_to_action, world_goal_point
from trajslam_bench.agents.sb3_policy import CheckpointError, SB3Policy
from trajslam_bench.bench.runner import run_episode
from trajslam_bench.envs import HighLevelEnv
from trajslam_bench.envs.decisions import choose_trajectory_action
from trajslam_bench.envs.episode import Episode, EpisodeConfig
from trajslam_bench.envs.observations import context_grid, high_level_observation, observation_fingerprint
from trajslam_bench.mapping.map_channels import arena_reach, map_channels, world_window
from trajslam_bench.planning.paths import FreeSpacePaths
from trajslam_bench.training import TrainConfig, train


@pytest.mark.parametrize("theta", [0.0, 0.7, -2.5])
def test_a_goal_action_reads_forward_and_left_as_the_arena_channels_draw_them(theta):
    pose = np.array([1.0, 2.0, theta])
    ahead = goal_point(pose, [1.0, 0.0], 3.0)
    left = goal_point(pose, [0.0, 1.0], 3.0)
    np.testing.assert_allclose(ahead, pose[:2] + 3.0 * np.array([np.cos(theta), np.sin(theta)]), atol=1e-12)
    np.testing.assert_allclose(left, pose[:2] + 3.0 * np.array([-np.sin(theta), np.cos(theta)]), atol=1e-12)
    np.testing.assert_allclose(goal_point(pose, [5.0, -9.0], 3.0), goal_point(pose, [1.0, -1.0], 3.0))  # clipped
    with pytest.raises(ValueError, match="2 finite numbers"):
        goal_point(pose, [np.nan, 0.0], 3.0)


def test_the_goal_frame_is_the_arena_channels_picture():
    # a wall cell drawn where goal (a0, a1) points lands at the picture's pixel of that action
    episode = Episode(EpisodeConfig(scenario="wall-1"))
    episode.reset(seed=12)
    spec = episode.spec
    pose = np.array([spec.x0 + 1.1, spec.y0 + 1.3, 0.6])
    reach = arena_reach(spec)
    for a in ([0.3, 0.0], [0.0, -0.3], [0.2, 0.25]):
        grid = np.full(spec.shape, 127, np.uint8)
        c, r = spec.to_cell(goal_point(pose, a, reach))
        grid[r - 2:r + 3, c - 2:c + 3] = 0
        arena = map_channels(grid, spec, pose, np.zeros((0, 2)), 0.05)[0]
        row, col = np.argwhere(arena > 0).mean(axis=0)
        # pixel (row, col) of the 72-pixel window: row 0 is a0 = 1, column 0 is a1 = 1
        assert abs(row - 35.5 * (1 - a[0])) <= 1.0 and abs(col - 35.5 * (1 - a[1])) <= 1.0, (a, row, col)


@pytest.mark.parametrize("theta", [0.0, 2.2])
def test_the_world_goal_frame_is_the_world_channels_picture_whatever_the_heading(theta):
    # a world-goal names the same pixel of the world-frame picture from any pose
    episode = Episode(EpisodeConfig(scenario="walls-5"))
    episode.reset(seed=12)
    spec = episode.spec
    centre, half = world_window(spec)
    np.testing.assert_allclose(world_goal_point(spec, [0.0, 0.0]), centre)
    np.testing.assert_allclose(world_goal_point(spec, [1.0, -1.0]), centre + [half, -half])
    np.testing.assert_allclose(world_goal_point(spec, [3.0, -7.0]), world_goal_point(spec, [1.0, -1.0]))  # clipped
    with pytest.raises(ValueError, match="2 finite numbers"):
        world_goal_point(spec, [0.0, np.inf])
    pose = np.array([spec.x0 + 0.4, spec.y0 + 1.7, theta])
    for a in ([0.5, 0.0], [-0.6, -0.3], [0.2, 0.7]):
        grid = np.full(spec.shape, 127, np.uint8)
        c, r = spec.to_cell(world_goal_point(spec, a))
        grid[r - 2:r + 3, c - 2:c + 3] = 0
        arena = map_channels(grid, spec, pose, np.zeros((0, 2)), 0.05, frame="world")[0]
        row, col = np.argwhere(arena > 0).mean(axis=0)
        # column ~ +x ~ a0 and row ~ +y ~ a1, the window's centre at pixel 35.5
        assert abs(col - 35.5 * (1 + a[0])) <= 1.0 and abs(row - 35.5 * (1 + a[1])) <= 1.0, (a, row, col)


def test_a_world_goal_plans_like_a_robot_frame_goal_at_the_same_point():
    episode = _episode_after(2)
    context = episode.context("high")
    a = np.array([0.35, -0.4])
    world = goal_to_action(context, a, "world-goal")
    np.testing.assert_allclose(world.goal, world_goal_point(episode.spec, a))
    # the robot-frame action naming that point plans the same path
    pose = np.asarray(context.pose, float)
    d = world.goal - pose[:2]
    c, s = np.cos(pose[2]), np.sin(pose[2])
    ego = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]]) / arena_reach(episode.spec)
    robot = goal_to_action(context, ego, "goal")
    np.testing.assert_allclose(robot.goal, world.goal, atol=1e-9)
    np.testing.assert_array_equal(robot.target, world.target)
    np.testing.assert_array_equal(robot.action, world.action)
    with pytest.raises(ValueError, match="to plan a goal"):
        goal_to_action(context, a, "polar")


def _episode_after(decisions: int, seed: int = 3) -> Episode:
    episode = Episode(EpisodeConfig(scenario="wall-1", n_trajectories=6))
    episode.reset(seed=seed)
    for action in ([0.0, 1.0], [0.3, 1.0])[:decisions]:
        episode.set_target(action)
        episode.run_trajectory([0.0, 0.0, 0.0])
    return episode


@pytest.mark.slow
def test_a_goal_in_unexplored_space_leads_to_the_nearest_reachable_edge_of_the_map():
    episode = _episode_after(1)
    context = episode.context("high")
    position = np.asarray(context.pose)[:2]
    paths = FreeSpacePaths(context.grid, context.grid_spec, position, context.safety.margin,
                           context.safety.robot_radius)
    reachable = paths.spec.to_world(np.argwhere(np.isfinite(paths.distance))[:, ::-1])
    for action in ([1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]):
        plan = goal_to_action(context, action)
        # the target is reachable and no reachable cell is nearer the goal
        best = np.min(np.linalg.norm(reachable - plan.goal, axis=1))
        assert np.linalg.norm(plan.target - plan.goal) == pytest.approx(best, abs=1e-9)
        assert np.isfinite(paths.distance_to(plan.target[None]))[0]
        assert len(plan.path) >= 1 and np.allclose(plan.path[-1], plan.target)
        # the action is one the episode places without snapping far from the path
        loc = context.sensing_location(plan.action)
        assert context.sensing.d_min - 1e-9 <= loc.distance <= context.sensing.d_max + 1e-9
        if len(plan.path) > 3:
            assert np.min(np.linalg.norm(plan.path - loc.position, axis=1)) <= 0.05


@pytest.mark.slow
def test_a_goal_in_the_known_free_space_is_planned_to_itself():
    episode = _episode_after(2)
    context = episode.context("high")
    spec = context.grid_spec
    position = np.asarray(context.pose)[:2]
    paths = FreeSpacePaths(context.grid, spec, position, context.safety.margin, context.safety.robot_radius)
    rows, cols = np.nonzero(np.isfinite(paths.distance))
    cells = paths.spec.to_world(np.column_stack((cols, rows)))
    far = cells[int(np.argmax(np.linalg.norm(cells - position, axis=1)))]  # a reachable cell, far off
    # the goal action that names it, from the goal frame's inverse
    theta = float(context.pose[2])
    d = far - position
    forward, left = d @ [np.cos(theta), np.sin(theta)], d @ [-np.sin(theta), np.cos(theta)]
    plan = goal_to_action(context, np.array([forward, left]) / arena_reach(spec))
    assert np.linalg.norm(plan.target - far) <= 1e-6 and np.linalg.norm(plan.goal - far) <= 1e-9


@pytest.mark.slow
def test_the_goal_env_steps_with_the_plan_an_agent_would_make():
    env = HighLevelEnv("wall-1", high_action="goal", grid_view="maps", n_trajectories=3)
    twin = Episode(env.config)
    env.reset(seed=5)
    twin.reset(seed=env._episode_seed)
    for action in (np.array([0.8, -0.6], np.float32), np.array([-0.2, 0.9], np.float32)):
        plan = goal_to_action(twin.context("high"), action)
        _, _, term, trunc, info = env.step(action)
        np.testing.assert_array_equal(info["goal"], plan.goal)
        np.testing.assert_array_equal(info["goal_target"], plan.target)
        twin.set_target(plan.action)
        twin.run_trajectory(choose_trajectory_action(twin, env.low))
        np.testing.assert_array_equal(twin.ekf.pose, env.episode.ekf.pose)
        if term or trunc:
            break
    with pytest.raises(ValueError, match="high_action"):
        HighLevelEnv("wall-1", high_action="grid")


def test_the_goal_action_is_part_of_the_layout_and_the_polar_layout_is_unchanged():
    polar = observation_fingerprint("high", EpisodeConfig(grid_view="maps"))
    assert observation_fingerprint("high", EpisodeConfig(grid_view="maps"), "polar") == polar
    assert observation_fingerprint("high", EpisodeConfig(grid_view="maps"), "goal") != polar
    world = {observation_fingerprint("high", EpisodeConfig(grid_view="world-maps"), a) for a in ("polar", "world-goal")}
    assert len(world) == 2 and polar not in world
    # the fingerprint of the polar map-channel layout that td3-high was trained on before the goal action existed
    assert polar == "2cf7a4c03376b9f2"
    with pytest.raises(ValueError, match="high_action"):
        observation_fingerprint("low", EpisodeConfig(), "goal")
    with pytest.raises(ValueError, match="high_action applies to the high level"):
        TrainConfig("low", "wall-1", 10, "x", high_action="goal")
    with pytest.raises(ValueError, match="high_action must be"):
        TrainConfig("high", "wall-1", 10, "x", high_action="cartesian")


@pytest.mark.slow
@pytest.mark.parametrize("high_action, view", [("goal", "maps"), ("world-goal", "world-maps")])
def test_a_goal_policy_trains_loads_without_unpickling_and_plays_a_polar_track(tmp_path, high_action, view):
    cfg = TrainConfig("high", "wall-1", 4, str(tmp_path / "run"), n_envs=1, learning_starts_episodes=1, batch_size=4,
                      eval_every=4, eval_episodes=1, checkpoint_every=4, features_dim=16, net_arch=(16,),
                      high_action=high_action, env_kwargs={"n_trajectories": 2, "grid_view": view})
    out = train(cfg, progress=False).out
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["observation_fingerprint"] == observation_fingerprint("high", EpisodeConfig(grid_view=view),
                                                                          high_action)
    assert f"--high-action {high_action}" in manifest["command"]
    agent = SB3Policy(out / "model.zip", out / "manifest.json")
    assert agent.high_action == high_action and agent.grid_view == view
    # on a track's episode it returns the polar action its goal plans to, from the channels it draws
    episode = Episode(EpisodeConfig(scenario="wall-1", n_trajectories=2))
    episode.reset(seed=4)
    obs = high_level_observation(episode, episode.config.max_landmarks)
    context = episode.context("high")
    drawn = context_grid(context, grid_view=view)
    trained_on = Episode(EpisodeConfig(scenario="wall-1", n_trajectories=2, grid_view=view))
    trained_on.reset(seed=4)
    np.testing.assert_array_equal(drawn, high_level_observation(trained_on, trained_on.config.max_landmarks)["grid"])
    raw = agent.policy_action({**obs, "grid": drawn})
    np.testing.assert_array_equal(agent.act(obs, context), goal_to_action(context, raw, high_action).action)
    record = run_episode(EpisodeConfig(scenario="wall-1", n_trajectories=2), agent, "shortest-path", 12, 0)
    assert record.status == "ok" and record.trajectories >= 1
    with pytest.raises(ValueError, match="plans its goals on the map"):
        agent.act(obs, None)
    # a manifest that hides the goal action is refused by the layout fingerprint
    manifest["config"].pop("high_action")
    (out / "polar.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="observation layout"):
        SB3Policy(out / "model.zip", out / "polar.json")
    # `register` keeps the training's view and action: the baseline plays as the run's own manifest does
    from trajslam_bench.__main__ import main

    assert main(["register", "mine", "--level", "high", "--checkpoint", str(out / "model.zip"),
                 "--out", str(tmp_path / "baselines")]) == 0
    registered = SB3Policy(tmp_path / "baselines" / "mine-high" / "model.zip",
                           tmp_path / "baselines" / "mine-high" / "manifest.json")
    assert (registered.grid_view, registered.high_action) == (view, high_action)
    np.testing.assert_array_equal(registered.act(obs, context), agent.act(obs, context))
    from trajslam_bench.bench.register import register_checkpoint

    with pytest.raises(CheckpointError, match="polar.json: trained on observation layout"):
        register_checkpoint("other", "high", out / "model.zip", out=tmp_path / "baselines",
                            training_manifest=out / "polar.json")
    with pytest.raises(CheckpointError, match="not a low-level one"):
        register_checkpoint("other", "low", out / "model.zip", out=tmp_path / "baselines",
                            training_manifest=out / "manifest.json")
    with pytest.raises(CheckpointError, match="observation space"):  # without it: the thesis's one-channel grid
        register_checkpoint("other", "high", out / "model.zip", out=tmp_path / "baselines")
