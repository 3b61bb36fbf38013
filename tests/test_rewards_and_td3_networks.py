"""Reward choices of both environments, and the TD3 networks' handling of the observations."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from trajslam_bench.agents.td3_policy import DetachedFeatures, SharedEncoderTD3Policy, TrajSlamExtractor
from trajslam_bench.envs import HighLevelEnv, LowLevelEnv
from trajslam_bench.envs.observations import high_level_space, low_level_space
from trajslam_bench.envs.rewards import parse_reward

FAST = dict(n_trajectories=2)


def _step(env, seed, action):
    env.reset(seed=seed)
    return env.step(np.asarray(action, float))


def test_low_level_reward_terms_add_up_with_their_weights():
    a = np.array([0.3, -0.2, 0.4])
    _, r_c2, _, _, info = _step(LowLevelEnv("wall-1", reward="c2", **FAST), 98, a)
    _, r_rmse, _, _, info_r = _step(LowLevelEnv("wall-1", reward="rmse", **FAST), 98, a)
    env = LowLevelEnv("wall-1", reward="c2+rmse+obstacle", reward_weights={"c2": 2.0, "rmse": 10.0}, **FAST)
    _, r_all, _, _, info_all = _step(env, 98, a)
    assert info["collided"] is False and info_r["rmse_position"] == info["rmse_position"]  # same episode, same physics
    assert r_rmse == pytest.approx(-(info["rmse_position"] + info["rmse_landmarks"]))
    obstacle = r_all - 2.0 * r_c2 - 10.0 * r_rmse
    assert -1.0 <= obstacle < 0.0  # mean over the ticks of exp(-clearance / 0.05)


def test_obstacle_term_grows_near_walls():
    from trajslam_bench.envs.rewards import ObstacleCost

    env = LowLevelEnv("wall-1", reward="obstacle", **FAST)
    env.reset(seed=12)
    cost = ObstacleCost(env.episode, 0.05, 0.05)
    arena = env.episode.arena
    seg = arena.segments()[0]
    near = seg.mean(0)  # the middle of a wall face
    far = np.array(arena.start_pose[:2])
    for p in (near, far):
        cost(type("R", (), {"pose_true": np.array([*p, 0.0])})())
    both = cost.take()
    cost(type("R", (), {"pose_true": np.array([*far, 0.0])})())
    assert both > cost.take()


def test_high_level_rewards_new_landmarks_sum_to_the_final_coverage_and_explored_is_a_gain():
    env = HighLevelEnv("landmarks-15", reward="new-landmarks", **FAST)
    env.reset(seed=1111)
    start = env.episode.coverage
    total, done = 0.0, False
    while not done:
        _, r, term, trunc, info = env.step(np.array([0.2, 1.0]))
        total += r
        done = term or trunc
    assert total == pytest.approx(info["coverage"] - start)
    env = HighLevelEnv("landmarks-15", reward="explored", **FAST)
    env.reset(seed=1111)
    _, r, _, _, _ = env.step(np.array([0.0, 1.0]))
    assert 0.0 < r <= 100.0
    default = HighLevelEnv("landmarks-15", **FAST)
    default.reset(seed=1111)
    _, r, _, _, info = default.step(np.array([0.0, 1.0]))
    assert r == pytest.approx(info["coverage"])  # eq. 4.11 unchanged


@pytest.mark.parametrize("reward,level,message", [
    ("c3", "low", "unknown low-level reward term"),
    ("c2+landmarks", "low", "high-level term"),
    ("explored+explored", "high", "repeats"),
    ("", "high", "terms joined"),
])
def test_bad_reward_names_are_refused(reward, level, message):
    with pytest.raises(ValueError, match=message):
        parse_reward(reward, level)
    with pytest.raises(ValueError, match=message):
        (LowLevelEnv if level == "low" else HighLevelEnv)("landmarks-15", reward=reward, **FAST)


def _obs(space, rng, n_filled=7):
    obs = {k: th.as_tensor(rng.uniform(0, 1, (2, *v.shape)).astype(np.float32)) for k, v in space.spaces.items()}
    m = space["mask"].shape[0]
    obs["mask"] = th.zeros(2, m)
    obs["mask"][:, :n_filled] = 1.0
    state = th.zeros(2, 3 + 2 * m)
    state[:, :3] = th.tensor([[0.3, -0.2, 0.7], [1.0, 0.5, -2.0]])
    state[:, 3:3 + 2 * n_filled] = th.as_tensor(rng.uniform(-1.5, 1.5, (2, 2 * n_filled)).astype(np.float32))
    obs["state"] = state
    return obs


@pytest.mark.parametrize("level", ["low", "high"])
def test_extractor_ignores_the_order_of_the_landmark_slots_and_the_empty_ones(level):
    rng = np.random.default_rng(0)
    space = low_level_space(48, 120) if level == "low" else high_level_space(48, 120)
    ex = TrajSlamExtractor(space).eval()
    obs = _obs(space, rng)
    if "grid" in obs:
        obs["grid"] = obs["grid"] * 255
    perm = th.tensor([4, 2, 6, 0, 1, 5, 3])
    shuffled = {k: v.clone() for k, v in obs.items()}
    lm = shuffled["state"][:, 3:17].reshape(2, 7, 2)[:, perm].reshape(2, 14)
    shuffled["state"][:, 3:17] = lm
    shuffled["state"][:, 17:] = 99.0  # garbage in the empty slots is masked out
    with th.no_grad():
        th.testing.assert_close(ex(obs), ex(shuffled), atol=1e-5, rtol=1e-5)
        moved = {k: v.clone() for k, v in obs.items()}
        moved["state"][:, 3] += 0.5  # a landmark moved: the features change
        assert not th.allclose(ex(obs), ex(moved))


def test_the_actor_reads_the_critic_extractor_without_owning_or_training_it():
    from gymnasium import spaces

    space = low_level_space(48, 120)
    policy = SharedEncoderTD3Policy(space, spaces.Box(-1, 1, (3,), np.float32), lambda _: 1e-3)
    assert isinstance(policy.actor.features_extractor, DetachedFeatures)
    assert policy.actor.features_extractor.extractor is policy.critic.features_extractor
    actor_params = {id(p) for p in policy.actor.parameters()}
    assert not actor_params & {id(p) for p in policy.critic.features_extractor.parameters()}
    obs = _obs(space, np.random.default_rng(1))
    policy.actor(obs).sum().backward()
    assert all(p.grad is None for p in policy.critic.features_extractor.parameters())


def test_a_pooled_grid_extractor_keeps_the_later_shapes_for_a_quarter_of_the_first_layer():
    from trajslam_bench.agents.td3_policy import default_policy_kwargs

    space = high_level_space(48, 120, grid_view="maps")
    plain, pooled = TrajSlamExtractor(space), TrajSlamExtractor(space, grid_pool=2)
    convs = [[m for m in ex.grid if isinstance(m, th.nn.Conv2d)] for ex in (plain, pooled)]
    # the same layers after the first, so the same joining layer
    assert [c.weight.shape for c in convs[0][1:]] == [c.weight.shape for c in convs[1][1:]]
    assert plain.join[0].weight.shape == pooled.join[0].weight.shape
    assert convs[1][0].kernel_size == (4, 4) and convs[1][0].stride == (2, 2)
    assert convs[1][0].weight.numel() * 4 == convs[0][0].weight.numel()
    # it sees the grid: another map, other features
    obs = _obs(space, np.random.default_rng(2))
    obs["grid"] = obs["grid"] * 255
    other = {k: v.clone() for k, v in obs.items()}
    other["grid"] = other["grid"].flip(-1)
    with th.no_grad():
        assert not th.allclose(pooled(obs), pooled(other))
    with pytest.raises(ValueError, match="grid_pool"):
        TrajSlamExtractor(space, grid_pool=3)
    # the pooling is AvgPool2d(2)'s
    from trajslam_bench.agents.td3_policy import MeanPool2x2

    x = th.rand(3, 8, 72, 72)
    th.testing.assert_close(MeanPool2x2()(x), th.nn.functional.avg_pool2d(x, 2))
    # the default configuration's kwargs are what they were before the option existed
    assert default_policy_kwargs("high")["features_extractor_kwargs"] == {"features_dim": 128}
    assert default_policy_kwargs("high", grid_pool=2)["features_extractor_kwargs"] == {"features_dim": 128,
                                                                                        "grid_pool": 2}
