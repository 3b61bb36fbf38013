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
