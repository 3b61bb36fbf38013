"""Both Gymnasium environments on real physics: checkers, seeding, vector envs, bad actions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import trajslam_bench  # noqa: F401  (registers the environments)
from trajslam_bench.envs import HighLevelEnv, LowLevelEnv

FAST = dict(n_trajectories=3)


@pytest.mark.parametrize("env_id,kwargs", [
    ("trajslam_bench/LowLevel-v0", dict(scenario="landmarks-15")),
    ("trajslam_bench/LowLevel-v0", dict(scenario="fixed-sensing", reward="c1")),
    ("trajslam_bench/HighLevel-v0", dict(scenario="wall-1")),
])
@pytest.mark.slow
def test_envs_pass_both_checkers(env_id, kwargs):
    env = gym.make(env_id, **kwargs, **FAST)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(LowLevelEnv(**kwargs, **FAST) if "Low" in env_id else HighLevelEnv(**kwargs, **FAST), warn=True)


def _rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((reward, info["rmse_position"], info["coverage"], obs["state"].copy()))
        if terminated or truncated:
            break
    return out


def test_same_seed_same_episode_metrics():
    actions = np.random.default_rng(0).uniform(-1, 1, (3, 3))
    a = _rollout(LowLevelEnv("wall-1", **FAST), 1111, actions)
    b = _rollout(LowLevelEnv("wall-1", **FAST), 1111, actions)
    assert len(a) == len(b) > 0
    for x, y in zip(a, b):
        assert x[:3] == y[:3]
        np.testing.assert_array_equal(x[3], y[3])


def test_low_level_reward_is_minus_trace_sum_and_collision_penalty():
    env = LowLevelEnv("landmarks-15", reward="c2", **FAST)
    env.reset(seed=12)
    _, reward, terminated, _, info = env.step(np.zeros(3))
    assert reward == pytest.approx(-info["sum_trace_P"]) and not info["collided"]
    env_c1 = LowLevelEnv("landmarks-15", reward="c1", **FAST)
    env_c1.reset(seed=12)
    _, reward1, _, _, info1 = env_c1.step(np.zeros(3))
    assert reward1 == pytest.approx(-info1["sum_trace_K"])


def test_collision_ends_low_level_episode_with_penalty():
    env = LowLevelEnv("walls-15", high="random", n_trajectories=10)
    hit = False
    for seed in range(6):
        env.reset(seed=seed)
        done = False
        while not done:
            # the widest loops the action space allows: they leave the safe corridor
            _, reward, terminated, truncated, info = env.step(np.array([1.0, 1.0, -1.0]))
            done = terminated or truncated
            if info["collided"]:
                assert reward == -2000.0 and terminated
                hit = True
        if hit:
            break
    assert hit, "wide loops among 15 walls should hit a wall within a few episodes"


def test_high_level_reward_is_coverage():
    env = HighLevelEnv("landmarks-15", **FAST)
    env.reset(seed=98)
    _, reward, terminated, truncated, info = env.step(np.array([0.0, 1.0]))
    assert reward == pytest.approx(info["coverage"]) or info["collided"]


def test_bad_actions_are_clear_errors_or_documented_clips():
    env = LowLevelEnv("landmarks-15", **FAST)
    env.reset(seed=12)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    _, _, _, _, info = env.step(np.array([5.0, -7.0, 0.0]))  # clipped to [-1, 1]
    assert info["steps"] > 0
    high = HighLevelEnv("landmarks-15", **FAST)
    high.reset(seed=12)
    with pytest.raises(ValueError):
        high.step(np.array([np.nan, 0.0]))


def test_unknown_agent_names_are_clear_errors():
    with pytest.raises(KeyError, match="unknown low-level agent 'teleport'"):
        HighLevelEnv("landmarks-15", low="teleport")
    with pytest.raises(KeyError, match="unknown high-level agent"):
        LowLevelEnv("landmarks-15", high="oracle-of-delphi")


def test_gymnasium_vector_env():
    envs = gym.vector.SyncVectorEnv([lambda: LowLevelEnv("landmarks-15", **FAST) for _ in range(2)])
    obs, _ = envs.reset(seed=[1, 2])
    assert obs["state"].shape == (2, envs.single_observation_space["state"].shape[0])
    obs, reward, terminated, truncated, _ = envs.step(np.zeros((2, 3), np.float32))
    assert reward.shape == (2,) and np.all(np.isfinite(reward))
    envs.close()


def test_sb3_subproc_vec_env():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([lambda: HighLevelEnv("landmarks-15", **FAST) for _ in range(2)], start_method="fork")
    try:
        venv.seed(5)
        obs = venv.reset()
        assert obs["grid"].shape == (2, 1, 72, 72) and obs["grid"].dtype == np.uint8
        obs, reward, done, info = venv.step(np.zeros((2, 2), np.float32))
        assert reward.shape == (2,)
    finally:
        venv.close()


def test_rgb_render_shows_the_arena():
    env = HighLevelEnv("wall-1", render_mode="rgb_array", **FAST)
    env.reset(seed=12)
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3 and image.std() > 10
    assert LowLevelEnv("wall-1", **FAST).render() is None
    with pytest.raises(ValueError, match="render_mode"):
        LowLevelEnv("wall-1", render_mode="human")


def _schema(info: dict, prefix: str = "") -> dict:
    """Every leaf of an info dict: its type and shape."""
    out = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out.update(_schema(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = (type(value), np.shape(value))
    return out


@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize("env_id,kwargs", [
    ("trajslam_bench/LowLevel-v0", dict(scenario="wall-1")),
    ("trajslam_bench/HighLevel-v0", dict(scenario="wall-1", low="random")),
])
def test_make_vec_stacks_the_infos_of_both_levels(env_id, kwargs, mode):
    """A collision predicted in one sub-environment and not the other still stacks."""
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, n_trajectories=4, **kwargs)
    try:
        envs.reset(seed=12)
        envs.action_space.seed(0)
        one_not_other = False
        for _ in range(4):
            _, reward, terminated, _, info = envs.step(envs.action_space.sample())
            assert not terminated.any() and np.all(np.isfinite(reward))
            pc = info["predicted_collision"]
            assert pc["index"].dtype.kind == "i" and pc["point"].shape == (2, 2) and pc["point"].dtype == np.float64
            assert pc["collides"].dtype == bool and info["aborted"].tolist() == ["", ""]
            assert np.isfinite(pc["point"]).all()  # the first contact, or the plan's end
            for i in range(2):
                if pc["collides"][i]:
                    assert pc["index"][i] >= 0 and pc["cause"][i] in ("occupied", "unknown", "outside")
                else:
                    assert pc["index"][i] == -1 and pc["cause"][i] == ""
            one_not_other |= bool(pc["collides"][0] != pc["collides"][1])
        assert one_not_other  # the seeds above make the mixed case happen
    finally:
        envs.close()


def test_info_keys_keep_their_type_at_every_step_and_without_a_trajectory():
    from trajslam_bench.envs.infos import sensing_info, trajectory_info

    for env, action in ((LowLevelEnv("walls-15", high="random", n_trajectories=6), np.array([1.0, 1.0, -1.0])),
                        (HighLevelEnv("walls-15", low="random", n_trajectories=6), np.array([0.9, 1.0]))):
        _, reset_info = env.reset(seed=4)
        assert _schema(reset_info) == {"episode_seed": (int, ()), "coverage": (float, ()), "aborted": (str, ())}
        schemas, done = [], False
        while not done:
            _, _, terminated, truncated, info = env.step(action)
            schemas.append(_schema(info))
            done = terminated or truncated
        assert all(s == schemas[0] for s in schemas), schemas
        assert schemas[0]["predicted_collision.point"] == (np.ndarray, (2,))
    # a high-level step that ran no trajectory (no valid sensing location) has the same keys
    assert _schema(trajectory_info(None)) == _schema(trajectory_info(env.episode.trajectories[-1]))
    assert _schema(sensing_info({})) == _schema(sensing_info(
        {"distance": 0.3, "angle": 0.1, "angle_snapped": True, "distance_clipped": False, "backed_off": False}))


@pytest.mark.slow
def test_a_longer_horizon_given_to_make_takes_effect():
    assert gym.spec("trajslam_bench/LowLevel-v0").max_episode_steps == trajslam_bench.MAX_EPISODE_STEPS == 10

    def length(**kwargs):
        env = gym.make("trajslam_bench/LowLevel-v0", scenario="landmarks-30", stop_when_all_discovered=False,
                       **kwargs)
        env.reset(seed=12)
        steps, done = 0, False
        while not done:
            _, _, terminated, truncated, _ = env.step(np.zeros(3, np.float32))
            steps, done = steps + 1, terminated or truncated
        assert truncated and not terminated
        return steps, env.spec.max_episode_steps

    assert length(n_trajectories=12) == (12, 12)  # the registered 10 would cut it at 10
    assert length() == (10, 10)
    assert length(n_trajectories=3) == (3, 10)
    assert length(n_trajectories=12, max_episode_steps=5) == (5, 5)  # an explicit limit stands
