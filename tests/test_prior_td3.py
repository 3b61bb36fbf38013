"""ActionPriorTD3: plain TD3 when the prior is off, TD3+prior otherwise; saved and loaded by SB3 and the safe loader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise

import trajslam_bench
from trajslam_bench.agents.sb3_policy import load_policy
from trajslam_bench.agents.td3_policy import SharedEncoderTD3Policy, default_policy_kwargs
from trajslam_bench.envs import HighLevelEnv, LowLevelEnv
from trajslam_bench.training.prior_td3 import ActionPriorTD3

SHIPPED = Path(trajslam_bench.__file__).parent / "baselines"
PRIOR = (0.5, -0.5, 0.5)


def _model(cls, seed: int = 3, **kw):
    env = LowLevelEnv("landmarks-15", n_trajectories=2)
    return cls(SharedEncoderTD3Policy, env, learning_starts=2, batch_size=8, buffer_size=100, seed=seed, device="cpu",
               action_noise=NormalActionNoise(np.zeros(3), 0.1 * np.ones(3)),
               policy_kwargs=default_policy_kwargs("low", 16, (16,)), **kw)


def _trained(cls, steps: int, patch=None, **kw):
    # built and trained one after the other: SB3 seeds torch's global generator when it builds a model, and the
    # target policy noise draws from it while training
    model = _model(cls, **kw)
    if patch is not None:
        patch(model)
    model.learn(steps)
    return model


def _weights(model) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().copy() for k, v in model.policy.state_dict().items()}


def _patched_like_before(model, weight: float, prior) -> None:
    """The actor objective as it was installed before the subclass: a wrapper around ``critic.q1_forward``."""
    critic = model.critic
    plain = type(critic).q1_forward.__get__(critic)
    target = th.as_tensor(np.asarray(prior, np.float32), dtype=th.float32)

    def q1_with_prior(obs, actions):
        q = plain(obs, actions)
        scale = q.abs().mean().detach()
        return q - weight * scale * ((actions - target.to(actions.device)) ** 2).mean(dim=1, keepdim=True)

    critic.q1_forward = q1_with_prior


def _fixed_observations(level: str, n: int = 3, **config) -> list[dict]:
    env = (LowLevelEnv if level == "low" else HighLevelEnv)("wall-1", n_trajectories=n + 1, **config)
    obs, _ = env.reset(seed=12)
    out = [obs]
    rng = np.random.default_rng(0)
    for _ in range(n - 1):
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        out.append(obs)
    return out


@pytest.mark.slow
def test_without_a_prior_it_trains_exactly_like_sb3_td3():
    ours, theirs = _trained(ActionPriorTD3, 12), _trained(TD3, 12)
    a, b = _weights(ours), _weights(theirs)
    assert a.keys() == b.keys()
    assert all(np.array_equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_with_a_prior_it_trains_exactly_like_the_patched_critic_it_replaces():
    ours = _trained(ActionPriorTD3, 12, action_prior=2.0, prior_action=PRIOR)
    before = _trained(TD3, 12, patch=lambda m: _patched_like_before(m, 2.0, PRIOR))
    plain = _trained(TD3, 12)
    a, b, c = _weights(ours), _weights(before), _weights(plain)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    # and the prior did change the actor (the comparison above is not between two plain runs)
    assert any(not np.array_equal(a[k], c[k]) for k in a if k.startswith("actor."))


@pytest.mark.slow
def test_a_strong_prior_pulls_the_actions_towards_the_prior_action():
    pulled = _trained(ActionPriorTD3, 30, action_prior=50.0, prior_action=PRIOR)
    free = _trained(ActionPriorTD3, 30)
    obs = _fixed_observations("low")

    def distance(m) -> float:
        return float(np.mean([np.sum((m.predict(o, deterministic=True)[0] - PRIOR) ** 2) for o in obs]))

    assert distance(pulled) < distance(free)


@pytest.mark.slow
def test_a_prior_switched_off_after_its_steps_trains_on_as_plain_td3_from_there():
    # learning starts at step 2 and the prior is off from step 6: the run differs from plain TD3 (its first
    # updates were pulled) and from a prior that stays on (its later updates were not)
    limited = _trained(ActionPriorTD3, 14, action_prior=50.0, prior_action=PRIOR, action_prior_steps=6)
    always = _trained(ActionPriorTD3, 14, action_prior=50.0, prior_action=PRIOR)
    plain = _trained(ActionPriorTD3, 14)
    assert limited.prior_weight == 0.0 and always.prior_weight == 50.0
    a, b, c = _weights(limited), _weights(always), _weights(plain)
    actor = [k for k in a if k.startswith("actor.")]
    assert any(not np.array_equal(a[k], b[k]) for k in actor)
    assert any(not np.array_equal(a[k], c[k]) for k in actor)


def test_the_prior_s_steps_must_be_positive():
    with pytest.raises(ValueError, match="action_prior_steps"):
        _model(ActionPriorTD3, action_prior=1.0, action_prior_steps=0)


@pytest.mark.slow
def test_the_prior_is_saved_and_loaded_by_sb3_and_the_safe_loader_rebuilds_the_policy(tmp_path):
    model = _trained(ActionPriorTD3, 4, action_prior=0.25, prior_action=PRIOR, action_prior_steps=3)
    model.save(tmp_path / "m.zip")
    loaded = ActionPriorTD3.load(tmp_path / "m.zip", device="cpu")
    assert loaded.action_prior == 0.25 and loaded.prior_action == list(PRIOR) and loaded.action_prior_steps == 3
    # a plain TD3 policy: the pickle-free loader builds it, and it acts as the model does
    policy = load_policy(tmp_path / "m.zip", "low")
    for obs in _fixed_observations("low"):
        expected = model.predict(obs, deterministic=True)[0]
        assert np.array_equal(loaded.predict(obs, deterministic=True)[0], expected)
        assert np.array_equal(policy.predict(obs, deterministic=True)[0], expected)


@pytest.mark.parametrize("level", ["low", "high"])
@pytest.mark.slow
def test_the_shipped_checkpoints_load_as_action_prior_models_and_act_as_the_safe_loader_does(level):
    path = SHIPPED / f"td3-{level}" / "model.zip"
    manifest = json.loads((path.parent / "manifest.json").read_text())
    model = ActionPriorTD3.load(path, device="cpu")
    # a checkpoint written before the prior was a model setting loads as plain TD3
    assert model.action_prior in (0.0, manifest["hyperparameters"]["action_prior"])
    policy = load_policy(path, level, manifest=manifest)
    for obs in _fixed_observations(level, **manifest["config"]["env_kwargs"]):
        assert np.array_equal(model.predict(obs, deterministic=True)[0], policy.predict(obs, deterministic=True)[0])


def _high_model(replay_buffer_class=None, seed: int = 5):
    from stable_baselines3.common.buffers import DictReplayBuffer

    env = HighLevelEnv("wall-1", n_trajectories=3, grid_view="maps")
    return ActionPriorTD3(SharedEncoderTD3Policy, env, action_prior=0.1, learning_starts=1, batch_size=6,
                          buffer_size=40, seed=seed, device="cpu",
                          replay_buffer_class=replay_buffer_class or DictReplayBuffer,
                          policy_kwargs=default_policy_kwargs("high", 16, (16,), grid_pool=2))


@pytest.mark.slow  # steps a high-level environment
def test_a_buffer_of_pooled_map_views_gives_the_gradient_steps_of_the_plain_buffer_bit_for_bit():
    from stable_baselines3.common.preprocessing import preprocess_obs

    from trajslam_bench.agents.td3_policy import MeanPool2x2
    from trajslam_bench.training.replay import PooledMapsReplayBuffer

    plain = _high_model()
    pooled = _high_model(PooledMapsReplayBuffer)
    env = HighLevelEnv("wall-1", n_trajectories=6, grid_view="maps")
    obs, _ = env.reset(seed=12)
    rng = np.random.default_rng(1)
    for _ in range(12):
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        nxt, reward, done, truncated, _ = env.step(action)
        for model in (plain, pooled):
            model.replay_buffer.add({k: v[None] for k, v in obs.items()}, {k: v[None] for k, v in nxt.items()},
                                    action[None], np.array([reward]), np.array([done]), [{}])
        obs = env.reset(seed=int(rng.integers(100)))[0] if done or truncated else nxt
    assert pooled.replay_buffer.observations["grid"].nbytes == plain.replay_buffer.observations["grid"].nbytes
    # a sample's stored views are the extractor's first layer of the raw ones
    np.random.seed(0)
    a = plain.replay_buffer.sample(6)
    np.random.seed(0)
    b = pooled.replay_buffer.sample(6)
    raw = preprocess_obs(a.next_observations, plain.observation_space)["grid"]
    assert th.equal(MeanPool2x2()(raw), b.next_observations["grid"])
    stored = pooled.replay_buffer.next_observations["grid"].copy()
    b.next_observations["grid"].add_(1.0)  # a sample is the batch's own memory, not the buffer's
    assert np.array_equal(stored, pooled.replay_buffer.next_observations["grid"])
    ext = pooled.critic.features_extractor
    assert th.equal(ext(pooled.preprocessed(b.observations), grid_pooled=True),
                    ext(preprocess_obs(a.observations, plain.observation_space)))
    from stable_baselines3.common.logger import configure

    for model in (plain, pooled):
        model.set_logger(configure(None, []))
        np.random.seed(3)
        th.manual_seed(3)
        model._n_updates = 0
        model.train(gradient_steps=4, batch_size=6)
    assert _weights(plain).keys() == _weights(pooled).keys()
    assert all(np.array_equal(_weights(plain)[k], _weights(pooled)[k]) for k in _weights(plain))
    assert not np.array_equal(_weights(plain)["critic.qf0.0.weight"], _weights(_high_model())["critic.qf0.0.weight"])


def test_a_pooled_buffer_needs_uint8_map_views_with_even_sides():
    from gymnasium import spaces

    from trajslam_bench.training.replay import PooledMapsReplayBuffer

    action = spaces.Box(-1, 1, (2,))
    for grid in (spaces.Box(0, 255, (1, 7, 8), np.uint8), spaces.Box(0, 1, (1, 8, 8), np.float32)):
        with pytest.raises(ValueError, match="PooledMapsReplayBuffer needs a uint8"):
            PooledMapsReplayBuffer(4, spaces.Dict({"grid": grid}), action)
    with pytest.raises(ValueError, match="PooledMapsReplayBuffer needs a uint8"):
        PooledMapsReplayBuffer(4, spaces.Dict({"lidar": spaces.Box(0, 1, (3,))}), action)
