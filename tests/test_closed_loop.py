"""The closed loop on real physics: following, the valid region, reproducibility, every pairing."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.agents import agent_names
from trajslam_bench.bench import run_episode
from trajslam_bench.bench.harness import contenders
from trajslam_bench.envs import Episode, EpisodeConfig
from trajslam_bench.seeding import TEST_SEEDS as OPEN_SEEDS
from trajslam_bench.world import scenario_names


def _ahead(episode, distance):
    p = episode.ekf.pose
    return p[:2] + distance * np.array([np.cos(p[2]), np.sin(p[2])])


@pytest.mark.parametrize("action,tolerance", [
    (np.zeros(3), 0.05),                    # the straight line
    (np.array([0.6, 0.3, -0.3]), 0.10),      # a gentle S
    (np.array([-0.3, -0.5, 0.5]), 0.16),     # a curve that starts backwards
])
def test_bezier_followed_by_pd_ends_near_its_sensing_location(action, tolerance):
    """In open space the robot ends within ``tolerance`` m of a location 0.3 m ahead after the
    25 goals (truth, not the estimate), plus the ticks the goals waited while it turned on
    the spot. Wilder loops than these outrun the 0.5 m/s base and end further away: a
    physical limit the agent has to learn."""
    episode = Episode(EpisodeConfig(scenario="landmarks-15"))
    errors = []
    for seed in OPEN_SEEDS:
        episode.reset(seed)
        episode.set_target_point(_ahead(episode, 0.3))
        result = episode.run_trajectory(action)
        assert result.steps == 25 + result.turn_ticks and not result.collided
        assert result.turn_ticks <= episode.config.rotate.max_hold
        errors.append(result.target_error)
    assert max(errors) < tolerance, errors


@pytest.mark.slow
def test_valid_region_keeps_every_sensing_location_clear_of_lidar_hits():
    episode = Episode(EpisodeConfig(scenario="walls-15", n_trajectories=8))
    rng = np.random.default_rng(0)
    checked = 0
    for seed in (12, 98):
        episode.reset(seed)
        while not episode.done:
            pose, scan = episode.ekf.pose, episode.frame
            hit = scan.scan_ranges < episode.config.lidar.max_range - 1e-6
            a = scan.scan_angles[hit] + pose[2]
            hits = pose[:2] + scan.scan_ranges[hit, None] * np.stack([np.cos(a), np.sin(a)], 1)
            episode.set_target(rng.uniform(-1, 1, 2))
            if episode.done:
                break
            if len(hits):
                margin = episode.config.safety.margin  # robot radius + 0.1 m from its edge
                assert margin == pytest.approx(0.15)
                assert np.min(np.linalg.norm(hits - episode.target, axis=1)) >= margin - 1e-9
                checked += 1
            episode.run_trajectory(rng.uniform(-0.3, 0.3, 3))
    assert checked >= 5


def test_same_seed_same_episode_metrics_twice():
    def strip(r):
        return {k: v for k, v in r.as_dict().items() if k not in ("wall_time_s", "timings_s")}

    a = run_episode(EpisodeConfig(scenario="wall-1", n_trajectories=4), "random", "random", seed=4321)
    b = run_episode(EpisodeConfig(scenario="wall-1", n_trajectories=4), "random", "random", seed=4321)
    assert strip(a) == strip(b)
    c = run_episode(EpisodeConfig(scenario="wall-1", n_trajectories=4), "random", "random", seed=123)
    assert strip(a) != strip(c)


def test_fixed_scenarios_visit_every_prescribed_location():
    result = run_episode(EpisodeConfig(scenario="fixed-sensing"), "fixed", "shortest-path", seed=12)
    assert result["trajectories"] == 5
    assert result["coverage"] == 100.0


@pytest.mark.parametrize("scenario", sorted(scenario_names()))
@pytest.mark.slow
def test_every_scenario_runs_with_every_baseline_pair(scenario):
    config = EpisodeConfig(scenario=scenario, n_trajectories=2)
    episode = Episode(config)
    highs = ["fixed"] if episode.world.scenario.has_fixed_locations else [s.name for s in contenders("high")]
    for high in highs:
        for low in agent_names("low"):
            r = run_episode(episode, high, low, seed=12)
            assert 1 <= r["trajectories"] <= 2 or r["aborted"]
            for key in ("rmse_position", "rmse_orientation", "coverage", "collision_free"):
                assert key in r
            assert 0.0 <= r["coverage"] <= 100.0


@pytest.mark.parametrize("level", ["low", "high"])
def test_an_episode_scores_the_same_through_the_env_and_the_runner(level):
    """Episode identity: (seed, k) gives one episode whichever entry point drives it."""
    from trajslam_bench.agents import make_agent
    from trajslam_bench.envs import HighLevelEnv, LowLevelEnv
    from trajslam_bench.seeding import agent_seed, episode_seed

    seed, k = 98, 2
    cfg = dict(scenario="wall-1", n_trajectories=4)
    if level == "low":
        env = LowLevelEnv(high="random", **cfg)  # the partner is random: its seeding matters
    else:
        env = HighLevelEnv(low="random", **cfg)
    env.reset(seed=seed)
    for _ in range(k):
        env.reset()
    world_seed = env.unwrapped.episode.world.episode_seed
    assert world_seed == episode_seed(seed, k)
    agent = make_agent(level, "random")
    agent.reset(agent_seed(world_seed, level))
    per_env, done = [], False
    obs = None
    while not done:
        _, _, terminated, truncated, info = env.step(agent.act(obs))
        per_env.append(info)
        done = terminated or truncated
    pair = ("random", "random")
    record = run_episode(EpisodeConfig(**cfg), *pair, seed, k)
    assert record.episode_seed == world_seed
    assert len(record.per_trajectory) == len(per_env)
    for a, b in zip(record.per_trajectory, per_env):
        for key in ("rmse_position", "rmse_landmarks", "sum_trace_P", "collided", "steps"):
            assert a[key] == b[key] or (a[key] != a[key] and b[key] != b[key]), key


@pytest.mark.slow
def test_classic_pairs_do_not_crash_on_walls_15():
    """The tracks a scorer can trust: the classic pairs over the five test seeds on 15 random walls.

    Before the footprint-aware safety (margin from the robot's edge, map-checked straight
    paths, the exit rule) and the turn-on-the-spot follower, nearest-landmark +
    shortest-path crashed in 19 of 20 such episodes and frontier + shortest-path in 9.
    """
    episode = Episode(EpisodeConfig(scenario="walls-15"))
    crashes = {}
    for high in ("frontier", "nearest-landmark"):
        records = [run_episode(episode, high, "shortest-path", seed) for seed in OPEN_SEEDS]
        crashes[high] = sum(r.collided for r in records)
        assert all(r.aborted is None for r in records), [r.aborted for r in records]
    assert sum(crashes.values()) <= 1, crashes


def test_low_level_info_reports_the_predicted_collision():
    from trajslam_bench.envs import LowLevelEnv

    env = LowLevelEnv(scenario="walls-15", n_trajectories=3)
    env.reset(seed=12)
    _, _, _, _, straight = env.step(np.zeros(3))  # the straight line the valid region keeps clear
    predicted = straight["predicted_collision"]
    assert set(predicted) == {"collides", "index", "point", "cause", "clearance"}
    assert isinstance(predicted["collides"], bool) and isinstance(predicted["clearance"], float)
    assert predicted["cause"] != "occupied"
    _, _, _, _, loop = env.step(np.array([1.0, 1.0, -1.0]))  # a wide loop into space the map does not know
    assert loop["predicted_collision"]["collides"] and loop["predicted_collision"]["cause"] in ("unknown", "occupied")
