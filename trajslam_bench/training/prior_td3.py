"""TD3 with a pull of the actor towards a fixed action, and updates that overlap the environments.

The actor maximises ``Q(s, a) - action_prior * mean|Q| * mean((a - prior_action)^2)``
(see ``TrainConfig.action_prior``); the critics learn as in plain TD3. The two settings are
attributes of the model, so Stable-Baselines3's ``save`` writes them into the checkpoint's
data and ``ActionPriorTD3.load`` restores them; the policy (``policy.pth``) is a plain TD3
policy, which the pickle-free loader (:func:`trajslam_bench.agents.sb3_policy.load_policy`)
rebuilds as it rebuilds any other.

With ``overlap`` the gradient steps that Stable-Baselines3 runs after each rollout are held
back and run inside the next vector step, between sending the actions to the environments'
processes and collecting what they return (:class:`~trajslam_bench.training.envs.OverlappedVecEnv`
calls :meth:`ActionPriorTD3.run_pending`). The updates see the same replay data as without
it; only the policy that picks each action is one gradient phase older.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import time

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.preprocessing import is_image_space, preprocess_obs
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

__all__ = ["ActionPriorTD3"]


class ActionPriorTD3(TD3):
    """Stable-Baselines3's TD3 with an optional pull of the actor towards ``prior_action``.

    Args:
        policy, env: as :class:`stable_baselines3.TD3`.
        action_prior: weight of the pull, scaled by the batch's mean ``|Q|`` as in TD3+BC
            (0: plain TD3, and :meth:`train` is SB3's own).
        prior_action: the action the actor is pulled towards (default zeros).
        action_prior_steps: environment steps (``num_timesteps``) after which the pull is
            switched off, once the critic is warm (default ``None``: it stays on).
        overlap: hold each rollout's gradient steps back until the next vector step is in
            flight (see the module docstring); the environment must call :meth:`run_pending`.
        **kwargs: the other :class:`stable_baselines3.TD3` arguments.
    """

    def __init__(self, policy: Any, env: Any, action_prior: float = 0.0,
                 prior_action: Sequence[float] | None = None, action_prior_steps: int | None = None,
                 overlap: bool = False, **kwargs: Any) -> None:
        if action_prior < 0:
            raise ValueError(f"action_prior must be >= 0, got {action_prior!r}")
        if action_prior_steps is not None and action_prior_steps < 1:
            raise ValueError(f"action_prior_steps must be >= 1 or None, got {action_prior_steps!r}")
        # plain floats, so that save() writes them as JSON and load() restores them without unpickling
        self.action_prior = float(action_prior)
        self.prior_action = None if prior_action is None else [float(a) for a in prior_action]
        self.action_prior_steps = None if action_prior_steps is None else int(action_prior_steps)
        self.overlap = bool(overlap)
        self._pending = (0, 0)  # (gradient steps, batch size) held back for the next vector step
        self.overlapped_train_s = 0.0  # seconds of gradient steps run inside vector steps
        self.held_back_at_end = 0  # gradient steps the end of the last learn() ran after the last rollout
        super().__init__(policy, env, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_pending", "overlapped_train_s", "held_back_at_end"]

    def run_pending(self) -> None:
        """Run the gradient steps held back since the last rollout (the environments are stepping now)."""
        n, batch_size = self._pending
        if n <= 0:
            return
        self._pending = (0, 0)
        t = time.perf_counter()
        self._train_now(n, batch_size)
        self.policy.set_training_mode(False)  # back to acting, as the rollout left it
        self.overlapped_train_s += time.perf_counter() - t

    def learn(self, *args: Any, **kwargs: Any) -> Any:
        """SB3's ``learn``; with ``overlap``, the gradient steps still held back at the end run before it returns
        (their number is kept in ``held_back_at_end``: a model evaluated at the last step was not yet this one)."""
        try:
            return super().learn(*args, **kwargs)
        finally:
            self.held_back_at_end = self._pending[0]
            self.run_pending()

    @property
    def prior_weight(self) -> float:
        """The pull's weight now: ``action_prior``, or 0 once ``action_prior_steps`` are played."""
        if self.action_prior_steps is not None and self.num_timesteps >= self.action_prior_steps:
            return 0.0
        return self.action_prior

    def _prior_target(self) -> th.Tensor:
        shape = self.action_space.shape
        assert shape is not None  # a Box action space
        target = np.zeros(shape) if self.prior_action is None else np.asarray(self.prior_action, np.float32)
        return th.as_tensor(target, dtype=th.float32, device=self.device)

    def actor_objective(self, observations: Any, target: th.Tensor) -> th.Tensor:
        """Per-sample objective the actor maximises: ``Q1(s, pi(s))`` less the prior's pull."""
        actions = self.actor(observations)
        return self._pulled(self.critic.q1_forward(observations, actions), actions, target)

    def _pulled(self, q: th.Tensor, actions: th.Tensor, target: th.Tensor) -> th.Tensor:
        """``q`` less the prior's pull on ``actions`` at its weight now (``q`` itself at weight 0)."""
        weight = self.prior_weight
        if weight == 0:
            return q
        scale = q.abs().mean().detach()
        return q - weight * scale * ((actions - target) ** 2).mean(dim=1, keepdim=True)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """The gradient steps after a rollout: now (:meth:`_train_now`), or with ``overlap`` in the next vector step."""
        if self.overlap:
            held, _ = self._pending
            self._pending = (held + int(gradient_steps), int(batch_size))
            return
        self._train_now(gradient_steps, batch_size)

    def _train_now(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's ``TD3.train``, with :meth:`actor_objective` as the actor's loss when the prior is on.

        The loop follows ``stable_baselines3.td3.TD3.train`` step for step (the same random
        draws in the same order), so that only the actor's loss differs from plain TD3.
        With the suite's shared extractor (``SharedEncoderTD3Policy``, ``critic_encoder``)
        each batch's features are computed once where SB3 computes them twice: the target
        actor reads the target critic's extractor and the actor the critic's, both without
        gradient, so the numbers are the same and a gradient step does less work.
        """
        shared = bool(getattr(self.policy, "critic_encoder", False))
        if self._pooled_key() and not shared:
            raise ValueError("a PooledMapsReplayBuffer needs the shared extractor (SharedEncoderTD3Policy with "
                             "critic_encoder=True): only its gradient step reads pooled map views")
        if self.prior_weight == 0 and not shared:
            super().train(gradient_steps, batch_size)
            return
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        target = self._prior_target()

        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            if shared:
                # the critic, its target and the actor's objective read one batch's two sides
                observations = self.preprocessed(replay_data.observations)
                next_observations = self.preprocessed(replay_data.next_observations)
            # n-step replay (SB3 >= 2.6) stores the discounts; older replay data has none
            discounts = getattr(replay_data, "discounts", None)
            if discounts is None:
                discounts = self.gamma

            with th.no_grad():
                noise = replay_data.actions.clone().data.normal_(0, self.target_policy_noise)
                noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
                if shared:
                    features = self.features(self.critic_target.features_extractor, next_observations)
                    next_actions = (self.actor_target.mu(features) + noise).clamp(-1, 1)
                    pair = th.cat([features, next_actions], dim=1)
                    next_q_values = th.cat([q(pair) for q in self.critic_target.q_networks], dim=1)
                else:
                    next_actions = (self.actor_target(replay_data.next_observations) + noise).clamp(-1, 1)
                    next_q_values = th.cat(self.critic_target(replay_data.next_observations, next_actions), dim=1)
                next_q_values, _ = th.min(next_q_values, dim=1, keepdim=True)
                target_q_values = replay_data.rewards + (1 - replay_data.dones) * discounts * next_q_values

            if shared:
                # ContinuousCritic.forward on the preprocessed batch (the critic owns its extractor)
                pair = th.cat([self.features(self.critic.features_extractor, observations), replay_data.actions],
                              dim=1)
                current_q_values = tuple(q(pair) for q in self.critic.q_networks)
            else:
                current_q_values = self.critic(replay_data.observations, replay_data.actions)
            critic_loss = sum(F.mse_loss(current_q, target_q_values) for current_q in current_q_values)
            assert isinstance(critic_loss, th.Tensor)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            if self._n_updates % self.policy_delay == 0:
                if shared:
                    actor_loss = -self._shared_actor_objective(observations, target).mean()
                else:
                    actor_loss = -self.actor_objective(replay_data.observations, target).mean()
                actor_losses.append(actor_loss.item())
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()

                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
                polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
                polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if len(actor_losses) > 0:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))

    def preprocessed(self, observations: Any) -> Any:
        """``preprocess_obs`` of a replay batch as the policy's networks apply it, the same numbers in less work.

        A gradient step reads each side of its batch two or three times; converting it once
        saves the rest, and an image's ``uint8 -> float / 255`` is divided in place in the
        new float tensor (a 128-view batch of 8 x 72 x 72 maps is 21 MB per conversion).
        """
        space, normalize = self.policy.observation_space, self.policy.normalize_images
        if not isinstance(space, spaces.Dict) or not isinstance(observations, dict):
            return preprocess_obs(observations, space, normalize_images=normalize)
        pooled = self._pooled_key()
        out = {}
        for key, value in observations.items():
            if key == pooled:  # stored as the extractor's first layer makes it
                out[key] = value
            elif normalize and value.dtype == th.uint8 and is_image_space(space[key]):
                out[key] = value.float().div_(255.0)
            else:
                out[key] = preprocess_obs(value, space[key], normalize_images=normalize)
        return out

    def _pooled_key(self) -> str | None:
        """The entry the replay buffer stores pooled (:class:`PooledMapsReplayBuffer`), if any."""
        from trajslam_bench.training.replay import PooledMapsReplayBuffer

        buffer = self.replay_buffer
        return buffer.pooled_key if isinstance(buffer, PooledMapsReplayBuffer) else None

    def features(self, extractor: Any, observations: Any) -> th.Tensor:
        """``extractor``'s features of a :meth:`preprocessed` batch (map views pooled where the buffer pooled them)."""
        return extractor(observations, grid_pooled=True) if self._pooled_key() else extractor(observations)

    def _shared_actor_objective(self, observations: Any, target: th.Tensor) -> th.Tensor:
        """:meth:`actor_objective` (plain ``Q1`` without the prior) from one pass of the critic's extractor.

        ``observations`` are already :meth:`preprocessed`.
        """
        with th.no_grad():
            features = self.features(self.critic.features_extractor, observations)
        actions = self.actor.mu(features)
        return self._pulled(self.critic.q_networks[0](th.cat([features, actions], dim=1)), actions, target)
