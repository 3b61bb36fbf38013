"""The networks of the suite's TD3 agents (thesis figures 4.4 and 4.6), as Stable-Baselines3 classes.

Both levels observe a ``Dict`` (see :mod:`trajslam_bench.envs.observations`). One feature
extractor serves both:

* **LIDAR** ranges (already in ``[0, 1]``): two 1-D convolutions with circular padding (the
  fan covers the full circle, so its first and last rays are neighbours).
* **Occupancy grid** (high level, uint8 ``(1, 72, 72)``; SB3 scales it to ``[0, 1]``): a small
  three-layer CNN, a fraction of the cost of SB3's NatureCNN.
* **EKF state** (metres and radians): the landmark slots are moved into the robot's frame
  (and, at the low level, beside the next sensing location), divided by ``length_scale``,
  passed one by one through a shared MLP and pooled over the mask (max and mean). The slots
  are in the order the filter met the landmarks, which says nothing, so the encoding must
  not depend on it; the masked pooling makes it independent of the order and of how many
  slots are filled.
* **Sensing locations and the previous action** (low level): in the robot's frame, scaled.

The parts are joined by the first fully connected layer (its output is the extractor's
``features_dim``); the critic concatenates the action after it, as in the thesis's
figures, and both heads add ``net_arch`` layers.

:class:`SharedEncoderTD3Policy` lets the actor and the critic share one extractor, trained
by the critic's TD loss only; the actor reads its features without gradient (the
arrangement of SAC-AE and DrQ for image-based off-policy RL). That halves the CNN work of
a gradient step. SB3's own ``share_features_extractor=True`` trains the shared extractor
with the actor's loss instead.

Inference needs only these classes importable: ``TD3.load`` finds them by their module path.
"""

from __future__ import annotations

from typing import Any, cast

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

__all__ = ["TrajSlamExtractor", "MeanPool2x2", "SharedEncoderTD3Policy", "DetachedFeatures", "default_policy_kwargs",
           "count_parameters"]


class TrajSlamExtractor(BaseFeaturesExtractor):
    """Features of a high- or low-level observation (the level is read from the space's keys).

    Args:
        observation_space: the level's ``Dict`` space.
        features_dim: width of the joining fully connected layer.
        lidar_channels: channels of the two 1-D convolutions.
        grid_channels: channels of the three grid convolutions (high level).
        landmark_dim: width of the per-landmark MLP.
        length_scale: metres per unit of the robot-frame coordinates (the LIDAR range).
        grid_pool: ``2`` averages the grid over 2 x 2 cells before the first convolution, whose
            kernel and stride then halve (4 x 4, stride 2), so every later layer sees the
            shapes it sees at ``1`` (the default, the thesis's 8 x 8, stride 4) for a quarter
            of the first layer's work: on the 8-channel map view that layer is most of a
            gradient step.
    """

    def __init__(self, observation_space: spaces.Dict, features_dim: int = 128,
                 lidar_channels: tuple[int, int] = (8, 16), grid_channels: tuple[int, int, int] = (8, 16, 16),
                 landmark_dim: int = 32, length_scale: float = 0.6, grid_pool: int = 1) -> None:
        super().__init__(observation_space, features_dim)
        keys = set(observation_space.spaces)
        need = {"state", "mask", "lidar"}
        if not need <= keys:
            raise ValueError(f"TrajSlamExtractor needs the keys {sorted(need)}, the space has {sorted(keys)}")
        self.low = "sensing" in keys
        self.has_grid = "grid" in keys
        self.length_scale = float(length_scale)
        n_rays = _shape(observation_space["lidar"])[0]
        c1, c2 = lidar_channels
        self.lidar = nn.Sequential(
            nn.Conv1d(1, c1, 5, stride=2, padding=2, padding_mode="circular"), nn.ReLU(),
            nn.Conv1d(c1, c2, 5, stride=2, padding=2, padding_mode="circular"), nn.ReLU(), nn.Flatten())
        n = 0
        with th.no_grad():
            n += self.lidar(th.zeros(1, 1, n_rays)).shape[1]
        lm_in = 6 if self.low else 3
        # one layer per slot keeps the (batch x slots) work small; the joining layer mixes the pooled features
        self.landmark = nn.Sequential(nn.Linear(lm_in, landmark_dim), nn.ReLU())
        n += 2 * landmark_dim + 1
        n += 4  # pose: position / scale and heading as cos, sin
        if self.low:
            n += 6 + _shape(observation_space["prev_action"])[0]  # start and target in the robot frame (x, y, r)
        if grid_pool not in (1, 2):
            raise ValueError(f"grid_pool must be 1 or 2, got {grid_pool!r}")
        if self.has_grid:
            g = _shape(observation_space["grid"])
            k1, k2, k3 = grid_channels
            first: list[nn.Module] = [nn.Conv2d(g[0], k1, 8, stride=4)] if grid_pool == 1 else [
                MeanPool2x2(), nn.Conv2d(g[0], k1, 4, stride=2)]
            self.grid = nn.Sequential(
                *first, nn.ReLU(),
                nn.Conv2d(k1, k2, 4, stride=2), nn.ReLU(),
                nn.Conv2d(k2, k3, 3, stride=1), nn.ReLU(), nn.Flatten())
            with th.no_grad():
                n += self.grid(th.zeros(1, *g)).shape[1]
        self.join = nn.Sequential(nn.Linear(n, features_dim), nn.ReLU())

    def _robot_frame(self, points: th.Tensor, pose: th.Tensor) -> th.Tensor:
        """``(B, k, 2)`` world points -> robot frame, in units of ``length_scale``."""
        c, s = th.cos(pose[:, 2])[:, None], th.sin(pose[:, 2])[:, None]
        d = points - pose[:, None, :2]
        x = c * d[..., 0] + s * d[..., 1]
        y = -s * d[..., 0] + c * d[..., 1]
        return th.stack((x, y), -1) / self.length_scale

    @staticmethod
    def _with_norm(p: th.Tensor) -> th.Tensor:
        return th.cat((p, th.linalg.vector_norm(p, dim=-1, keepdim=True)), -1)

    def forward(self, obs: dict[str, th.Tensor], grid_pooled: bool = False) -> th.Tensor:
        """The features of a preprocessed batch.

        ``grid_pooled``: the grid entry is already scaled and 2 x 2 averaged (``grid_pool=2``),
        as :class:`~trajslam_bench.training.replay.PooledMapsReplayBuffer` stores it, so the
        first layer is skipped.
        """
        state, mask = obs["state"], obs["mask"]
        pose = state[:, :3]
        b, m = mask.shape
        lms = self._robot_frame(state[:, 3:3 + 2 * m].reshape(b, m, 2), pose)
        per = [self._with_norm(lms)]
        parts = []
        if self.low:
            sensing = self._robot_frame(obs["sensing"].reshape(b, 2, 2), pose)
            per.append(self._with_norm(lms - sensing[:, 1:2]))
            parts += [self._with_norm(sensing).reshape(b, 6), obs["prev_action"]]
        h = self.landmark(th.cat(per, -1))  # (B, m, d)
        w = mask[..., None]
        count = w.sum(1)
        # ReLU features are >= 0, so zeroing the empty slots leaves the maximum over the filled
        # ones; a product is the same numbers as th.where at a fraction of its cost
        pooled_max = (h * (w > 0).to(h.dtype)).amax(1)
        pooled_mean = (h * w).sum(1) / count.clamp(min=1.0)
        heading = th.stack((th.cos(pose[:, 2]), th.sin(pose[:, 2])), -1)
        parts += [pooled_max, pooled_mean, count / m, pose[:, :2] / (5 * self.length_scale), heading,
                  self.lidar(obs["lidar"][:, None, :])]
        if self.has_grid:
            # the weights' dtype, not float32: evaluation runs a float64 copy (agents/inference.py)
            grid = obs["grid"].to(cast(nn.Linear, self.join[0]).weight.dtype)
            if grid_pooled:
                if not isinstance(self.grid[0], MeanPool2x2):
                    raise ValueError("grid_pooled=True needs an extractor built with grid_pool=2")
                parts.append(self.grid[1:](grid))
            else:
                parts.append(self.grid(grid))
        return self.join(th.cat(parts, -1))


class MeanPool2x2(nn.Module):
    """The mean of each 2 x 2 block of the last two dimensions (even sizes), as ``nn.AvgPool2d(2)``.

    Rows are added in pairs, then columns: on a batch of 256 map views (8 x 72 x 72) that is
    about 6 ms on one CPU thread, where ``AvgPool2d`` takes about 24 ms, as long as the
    convolution it lightens. It has no parameters, so a checkpoint stores nothing for it.
    """

    def forward(self, x: th.Tensor) -> th.Tensor:
        rows = x[..., ::2, :] + x[..., 1::2, :]
        # in place: the sum is a new tensor, and addition's backward does not read its output
        return (rows[..., ::2] + rows[..., 1::2]).mul_(0.25)


def _shape(space: spaces.Space) -> tuple[int, ...]:
    # the extractor's entries are Boxes, which always have one
    if space.shape is None:
        raise ValueError(f"observation entry {space} has no shape")
    return space.shape


class DetachedFeatures(nn.Module):
    """Another network's feature extractor, read without gradient and without owning its parameters.

    The wrapped extractor is kept outside the module tree, so the actor's optimiser, its
    soft target update and its ``state_dict`` leave it to the critic that owns it.
    """

    def __init__(self, extractor: BaseFeaturesExtractor) -> None:
        super().__init__()
        self._inner = [extractor]
        self.features_dim = extractor.features_dim

    @property
    def extractor(self) -> BaseFeaturesExtractor:
        return self._inner[0]

    def forward(self, obs: Any) -> th.Tensor:
        with th.no_grad():
            return self._inner[0](obs)


class SharedEncoderTD3Policy(TD3Policy):
    """TD3 policy whose actor reads the critic's feature extractor (see the module docstring).

    Args:
        critic_encoder: share the critic's extractor with the actor (default); ``False``
            gives SB3's TD3 policy (separate extractors, or ``share_features_extractor``).
        Other arguments: those of :class:`stable_baselines3.td3.policies.TD3Policy`; the
            extractor defaults to :class:`TrajSlamExtractor` and ``net_arch`` to ``[128, 128]``,
            so the class can be named alone (``policy: trajslam_bench.agents.td3_policy.SharedEncoderTD3Policy``).
    """

    def __init__(self, *args: Any, critic_encoder: bool = True, **kwargs: Any) -> None:
        self.critic_encoder = bool(critic_encoder)
        kwargs.setdefault("features_extractor_class", TrajSlamExtractor)
        if kwargs.get("net_arch") is None:
            kwargs["net_arch"] = [128, 128]
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        if not self.critic_encoder:
            return super()._build(lr_schedule)
        self.critic = self.make_critic(features_extractor=None)
        self.critic_target = self.make_critic(features_extractor=None)
        self.critic_target.load_state_dict(self.critic.state_dict())
        # a DetachedFeatures stands in for the extractor it wraps (forward and features_dim)
        shared = cast(BaseFeaturesExtractor, DetachedFeatures(self.critic.features_extractor))
        shared_target = cast(BaseFeaturesExtractor, DetachedFeatures(self.critic_target.features_extractor))
        self.actor = self.make_actor(features_extractor=shared)
        self.actor_target = self.make_actor(features_extractor=shared_target)
        self.actor_target.load_state_dict(self.actor.state_dict())
        # the optimizer's class takes lr as SB3's own policies pass it (Adam, ...)
        self.actor.optimizer = self.optimizer_class(self.actor.parameters(), lr=lr_schedule(1),
                                                    **self.optimizer_kwargs)
        self.critic.optimizer = self.optimizer_class(self.critic.parameters(), lr=lr_schedule(1),
                                                     **self.optimizer_kwargs)
        self.actor_target.set_training_mode(False)
        self.critic_target.set_training_mode(False)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["critic_encoder"] = self.critic_encoder
        return data


def default_policy_kwargs(level: str, features_dim: int = 128, net_arch: tuple[int, ...] = (128, 128),
                          critic_encoder: bool = True, grid_pool: int = 1) -> dict[str, Any]:
    """The ``policy_kwargs`` of the suite's TD3 agents for ``level`` (``"high"`` or ``"low"``).

    ``grid_pool`` (high level; see :class:`TrajSlamExtractor`) is written only where it is
    not 1, so the kwargs of a default configuration are what they were before it existed.
    """
    if level not in ("high", "low"):
        raise ValueError(f"level must be 'high' or 'low', got {level!r}")
    extractor: dict[str, Any] = {"features_dim": int(features_dim)}
    if int(grid_pool) != 1:
        extractor["grid_pool"] = int(grid_pool)
    return {"features_extractor_class": TrajSlamExtractor, "features_extractor_kwargs": extractor,
            "net_arch": list(net_arch), "critic_encoder": bool(critic_encoder)}


def count_parameters(module: nn.Module) -> int:
    """Trainable parameters of ``module`` (for reports)."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)

