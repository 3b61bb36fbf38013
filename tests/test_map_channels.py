"""Map channels for a coverage policy: geometry, the episode's view, and a policy that draws its own."""

from __future__ import annotations

import json

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from trajslam_bench.agents.sb3_policy import SB3Policy
from trajslam_bench.bench.runner import run_episode
from trajslam_bench.envs import HighLevelEnv
from trajslam_bench.envs.episode import Episode, EpisodeConfig
from trajslam_bench.envs.observations import context_grid, high_level_observation, observation_fingerprint
from trajslam_bench.geometry import GridSpec
from trajslam_bench.mapping.map_channels import MAP_CHANNELS, map_channels
from trajslam_bench.training import TrainConfig, train

SPEC = GridSpec(0.0, 0.0, 0.005, 620, 620)


def _grid_with(points):
    grid = np.full((SPEC.height, SPEC.width), 127, np.uint8)
    for x, y in points:
        c, r = SPEC.to_cell([x, y])
        grid[r, c] = 0
    return grid


@pytest.mark.parametrize("theta, ahead, left", [(0.0, (1.3, 1.0), (1.0, 1.3)), (np.pi / 2, (1.0, 1.3), (0.7, 1.0))])
def test_the_local_view_puts_the_heading_up_and_the_left_left(theta, ahead, left):
    grid = _grid_with([ahead, left])
    m = map_channels(grid, SPEC, [1.0, 1.0, theta], np.zeros((0, 2)), 0.05)
    assert m.shape == (len(MAP_CHANNELS), 72, 72) and m.dtype == np.uint8
    # 0.3 m at 1.44 m / 72 px is 15 px from the centre (35.5)
    rows, cols = np.argwhere(m[4] > 0).T
    got = sorted(zip(rows.tolist(), cols.tolist(), strict=True))
    assert len(got) == 2 and all(abs(a - b) <= 1 for p, q in zip(got, [(20, 35), (35, 20)], strict=True)
                                 for a, b in zip(p, q, strict=True)), got
    centre = np.argwhere(m[6] > 0).mean(axis=0)
    assert np.all(np.abs(centre - 35.5) <= 0.6)


def test_one_cell_walls_and_the_path_survive_the_arena_scale():
    grid = _grid_with([(2.9, 2.9)])  # one cell, far from the robot
    grid[100:110, 100:110] = 255
    path = np.array([[0.3, 0.3], [2.5, 0.3], [2.5, 2.5]])
    m = map_channels(grid, SPEC, [1.0, 1.0, 0.4], path, 0.05)
    assert (m[0] > 0).sum() >= 1 and (m[4] > 0).sum() == 0  # at the arena's scale only: out of the local window
    assert (m[1] > 0).sum() >= 1 and (m[3] > 0).sum() > 10 and (m[2] > 0).sum() >= 1
    assert set(np.unique(m)) <= {0, 255}


def test_the_world_frame_fills_the_picture_with_the_grid_and_ignores_the_heading():
    spec = GridSpec(0.0, 0.0, 0.005, 620, 400)  # not square: padded to a 3.1 m square, centred
    grid = np.full((spec.height, spec.width), 127, np.uint8)
    grid[:, :3] = grid[:, -3:] = 0  # the left and right edges, x = 0 and x = 3.1
    grid[195:205, 305:315] = 255  # explored: the grid's centre
    pictures = [map_channels(grid, spec, [2.3, 0.5, theta], np.array([[0.5, 0.5], [2.3, 0.5]]), 0.05,
                             frame="world") for theta in (0.0, 1.0, -2.0)]
    for m in pictures[1:]:
        np.testing.assert_array_equal(m[:4], pictures[0][:4])  # only the local scale turns with the robot
    assert not np.array_equal(pictures[1][4:], pictures[2][4:]) or not pictures[1][4:].any()
    m = pictures[0]
    occupied_cols = np.unique(np.nonzero(m[0])[1])
    assert occupied_cols.min() == 0 and occupied_cols.max() == 71  # the grid spans the whole width
    rows = np.unique(np.nonzero(m[0])[0])
    # 2.0 m of 3.1 m, centred: rows 13 to 58
    assert abs(rows.min() - 13) <= 1 and abs(rows.max() - 58) <= 1, (rows.min(), rows.max())
    explored = np.argwhere((m[1] > 0) & (m[0] == 0)).mean(axis=0)  # explored and free
    assert np.all(np.abs(explored - 35.5) <= 1.0)
    robot = np.argwhere(m[2] > 0).mean(axis=0)  # (2.3, 0.5): column 2.3 / 3.1 * 72, row (0.5 + 0.55) / 3.1 * 72
    assert abs(robot[1] - (2.3 / 3.1 * 72 - 0.5)) <= 1.0 and abs(robot[0] - (1.05 / 3.1 * 72 - 0.5)) <= 1.0, robot
    assert (m[3] > 0).sum() >= 30  # the 1.8 m path along x


def test_bad_inputs_are_refused():
    grid = _grid_with([])
    with pytest.raises(ValueError, match="pose"):
        map_channels(grid, SPEC, [np.nan, 0, 0], [], 0.05)
    with pytest.raises(ValueError, match="the spec"):
        map_channels(grid[:10], SPEC, [1, 1, 0], [], 0.05)
    with pytest.raises(ValueError, match="frame"):
        map_channels(grid, SPEC, [1, 1, 0], [], 0.05, frame="map")
    with pytest.raises(ValueError, match="grid_view"):
        EpisodeConfig(grid_view="top")


@pytest.mark.slow
def test_the_episode_observation_is_what_an_agent_draws_from_its_context():
    episode = Episode(EpisodeConfig(scenario="wall-1", grid_view="maps", n_trajectories=3))
    episode.reset(seed=12)
    for action in ([0.2, 0.9], [-0.5, 0.5], [0.9, 0.1]):
        obs = high_level_observation(episode, episode.config.max_landmarks)
        assert obs["grid"].shape == (8, 72, 72)
        np.testing.assert_array_equal(obs["grid"], context_grid(episode.context("high")))
        episode.set_target(action)
        episode.run_trajectory([0.0, 0.0, 0.0])
        if episode.done:
            break
    assert len(episode.path) > 20 and (obs["grid"][3] > 0).sum() > 0  # the path drawn


@pytest.mark.slow
def test_the_high_level_env_with_map_channels_passes_the_gymnasium_checker():
    env = HighLevelEnv("wall-1", grid_view="maps", n_trajectories=2)
    assert env.observation_space["grid"].shape == (8, 72, 72)
    check_env(env, skip_render_check=True)


@pytest.mark.slow
def test_a_policy_trained_on_map_channels_plays_a_track_that_observes_the_thesis_view(tmp_path):
    cfg = TrainConfig("high", "wall-1", 4, str(tmp_path / "run"), n_envs=1, learning_starts_episodes=1, batch_size=4,
                      eval_every=4, eval_episodes=1, checkpoint_every=4, features_dim=16, net_arch=(16,),
                      env_kwargs={"n_trajectories": 2, "grid_view": "maps"})
    out = train(cfg, progress=False).out
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["observation_fingerprint"] == observation_fingerprint("high", EpisodeConfig(grid_view="maps"))
    agent = SB3Policy(out / "model.zip", out / "manifest.json")
    assert agent.grid_view == "maps"
    record = run_episode(EpisodeConfig(scenario="wall-1", n_trajectories=2), agent, "shortest-path", 12, 0)
    assert record.status == "ok" and record.trajectories >= 1
    with pytest.raises(ValueError, match="decision context"):
        agent.act({}, None)
