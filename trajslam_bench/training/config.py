"""What a training run is: level, scenario, reward, partner, budget, seeds and TD3 hyper-parameters.

A :class:`TrainConfig` is written into every checkpoint and into the manifest of the
trained agent, and :meth:`TrainConfig.command` turns it back into the training command
that reproduces it. Hyper-parameters default to the thesis's Table 5.3 (with the learning
rate its later experiments use, 0.0004375).
"""

from __future__ import annotations

import shlex
from dataclasses import asdict, dataclass, field, fields
from typing import Any, TypedDict
from collections.abc import Mapping

from trajslam_bench.contract import DEFAULT_PARTNER
from trajslam_bench.seeding import TEST_SEEDS

__all__ = ["TrainConfig", "DEFAULT_PARTNER", "DEFAULT_REWARD", "TABLE_5_3"]


DEFAULT_REWARD = {"low": "c2", "high": "landmarks"}


class _Table53(TypedDict):
    # the keys and types of TABLE_5_3 (its integers stay integers)
    batch_size: int
    gamma: float
    tau: float
    learning_rate: float
    learning_starts_episodes: int
    policy_noise: float
    noise_clip: float
    policy_delay: int
    action_noise: float


TABLE_5_3: _Table53 = {"batch_size": 256, "gamma": 0.99, "tau": 0.005, "learning_rate": 0.0004375,
                       "learning_starts_episodes": 50, "policy_noise": 0.2, "noise_clip": 0.5, "policy_delay": 2,
                       "action_noise": 0.1}
"""Thesis Table 5.3 (start episodes 50 = random actions for the first 50 episodes' worth of steps)."""


@dataclass
class TrainConfig:
    """A training run of a TD3 agent at one level.

    Attributes:
        level: ``"low"`` (trajectories) or ``"high"`` (sensing locations).
        scenario: the training scenario.
        steps: environment steps (decisions) to train for, over all environments.
        seed: the protocol seed whose episode sequence the training draws (the thesis used 1).
        out: output folder (weights, manifest, curves, logs, checkpoints).
        name: the agent's name in the registry (``--low NAME`` / ``--high NAME``).
        partner: the agent at the other level (default :data:`DEFAULT_PARTNER`).
        reward: reward terms joined by ``+`` (:mod:`trajslam_bench.envs.rewards`).
        reward_weights: weight per reward term.
        collision_penalty: reward of a collision (default the level's: -2000 low, -200 high).
        obstacle_scale: length scale of the low level's ``obstacle`` term (m).
        n_envs: environments stepped in parallel (one process each).
        batch_size, gamma, tau, learning_rate, policy_noise, noise_clip, policy_delay:
            TD3 (Table 5.3).
        learning_starts_episodes: random-action warm-up, in episodes of ``n_trajectories`` steps.
        action_noise: standard deviation of the Gaussian exploration noise.
        action_prior: weight of a pull towards ``prior_action`` in the actor's objective (0:
            plain TD3). The actor maximises ``Q(s, a) - action_prior * mean|Q| * mean((a - prior)^2)``,
            TD3+BC's normalised regulariser with a fixed action in place of the data's: early in
            training, while the critic is still poor, a deterministic actor otherwise runs to a
            corner of the action box and the data it then collects cannot tell the critic better.
        prior_action: the action the prior pulls towards (default zeros: the straight line at
            the low level, straight ahead at mid distance at the high level).
        train_freq: environment steps (per environment) between gradient phases.
        gradient_steps: gradient steps per gradient phase.
        buffer_size: replay buffer capacity (default: ``steps``, everything is kept).
        features_dim, net_arch, critic_encoder: the networks
            (:mod:`trajslam_bench.agents.td3_policy`).
        eval_every, eval_episodes, eval_seed: periodic evaluation on held-out episodes.
        checkpoint_every: steps between checkpoints (model, replay buffer, logs).
        torch_threads: threads of the learner process.
        max_minutes: stop after this much wall time (training time, over all sessions of the
            run) even if ``steps`` are not done; the manifest then records the steps reached.
        env_kwargs: further :class:`~trajslam_bench.envs.episode.EpisodeConfig` fields.
    """

    level: str
    scenario: str
    steps: int
    out: str
    seed: int = 1
    name: str = "td3"
    partner: str | None = None
    reward: str | None = None
    reward_weights: dict[str, float] = field(default_factory=dict)
    collision_penalty: float | None = None
    obstacle_scale: float = 0.05
    n_envs: int = 2
    batch_size: int = TABLE_5_3["batch_size"]
    gamma: float = TABLE_5_3["gamma"]
    tau: float = TABLE_5_3["tau"]
    learning_rate: float = TABLE_5_3["learning_rate"]
    learning_starts_episodes: int = TABLE_5_3["learning_starts_episodes"]
    policy_noise: float = TABLE_5_3["policy_noise"]
    noise_clip: float = TABLE_5_3["noise_clip"]
    policy_delay: int = TABLE_5_3["policy_delay"]
    action_noise: float = TABLE_5_3["action_noise"]
    action_prior: float = 0.0
    prior_action: tuple[float, ...] | None = None
    train_freq: int = 1
    gradient_steps: int = 1
    buffer_size: int | None = None
    features_dim: int = 128
    net_arch: tuple[int, ...] = (128, 128)
    critic_encoder: bool = True
    eval_every: int = 2000
    eval_episodes: int = 10
    eval_seed: int = 7
    checkpoint_every: int = 1000
    torch_threads: int = 1
    max_minutes: float | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.level not in ("low", "high"):
            raise ValueError(f"level must be 'low' or 'high', got {self.level!r}")
        self.partner = self.partner or DEFAULT_PARTNER[self.level]
        self.reward = self.reward or DEFAULT_REWARD[self.level]
        self.net_arch = tuple(int(n) for n in self.net_arch)
        if self.prior_action is not None:
            self.prior_action = tuple(float(a) for a in self.prior_action)
            n = 3 if self.level == "low" else 2
            if len(self.prior_action) != n or any(not -1 <= a <= 1 for a in self.prior_action):
                raise ValueError(f"prior_action must be {n} numbers in [-1, 1] for the {self.level} level, got "
                                 f"{self.prior_action}")
        if self.action_prior < 0:
            raise ValueError(f"action_prior must be >= 0, got {self.action_prior!r}")
        self.reward_weights = {str(k): float(v) for k, v in dict(self.reward_weights).items()}
        for name in ("steps", "n_envs", "batch_size", "policy_delay", "train_freq", "gradient_steps", "eval_every",
                     "eval_episodes", "checkpoint_every", "torch_threads", "features_dim"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.learning_starts_episodes < 0:
            raise ValueError(f"learning_starts_episodes must be >= 0, got {self.learning_starts_episodes!r}")
        if self.max_minutes is not None and not self.max_minutes > 0:
            raise ValueError(f"max_minutes must be > 0, got {self.max_minutes!r}")
        if self.seed < 0 or self.eval_seed < 0:
            raise ValueError("seeds must be >= 0")
        if self.eval_seed in TEST_SEEDS:
            raise ValueError(f"eval_seed {self.eval_seed} is one of the test seeds {TEST_SEEDS}; evaluate on "
                             f"held-out episodes")
        if self.eval_seed == self.seed:
            raise ValueError(f"eval_seed equals the training seed {self.seed}; evaluate on held-out episodes")
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1 or not self.learning_rate > 0:
            raise ValueError("gamma and tau must lie in (0, 1] and the learning rate be > 0")
        from trajslam_bench.envs.rewards import parse_reward

        parse_reward(self.reward, self.level, self.reward_weights, self.obstacle_scale)

    # ------------------------------------------------------------------ derived
    @property
    def n_trajectories(self) -> int:
        from trajslam_bench.envs.episode import EpisodeConfig

        return int(self.env_kwargs.get("n_trajectories", EpisodeConfig().n_trajectories))

    @property
    def learning_starts(self) -> int:
        """Random-action steps before learning (50 episodes of ``n_trajectories`` steps)."""
        return int(self.learning_starts_episodes * self.n_trajectories)

    def env_options(self) -> dict[str, Any]:
        """Keyword arguments of the level's Gymnasium environment."""
        kw: dict[str, Any] = {"scenario": self.scenario, "reward": self.reward,
                              "reward_weights": dict(self.reward_weights), **self.env_kwargs}
        if self.level == "low":
            kw["high"] = self.partner
            kw["obstacle_scale"] = self.obstacle_scale
            if self.collision_penalty is not None:
                kw["collision_penalty_low"] = float(self.collision_penalty)
        else:
            kw["low"] = self.partner
            if self.collision_penalty is not None:
                kw["collision_penalty_high"] = float(self.collision_penalty)
        return kw

    def hyperparameters(self) -> dict[str, Any]:
        """The TD3 settings (for manifests and logs)."""
        keys = ("batch_size", "gamma", "tau", "learning_rate", "learning_starts_episodes", "policy_noise",
                "noise_clip", "policy_delay", "action_noise", "action_prior", "prior_action", "train_freq",
                "gradient_steps", "buffer_size",
                "features_dim", "net_arch", "critic_encoder", "n_envs")
        out = {k: getattr(self, k) for k in keys}
        out["net_arch"] = list(self.net_arch)
        out["prior_action"] = list(self.prior_action) if self.prior_action is not None else None
        out["buffer_size"] = int(self.buffer_size or self.steps)
        out["learning_starts"] = self.learning_starts
        return out

    # ------------------------------------------------------------------ (de)serialisation
    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["net_arch"] = list(self.net_arch)
        d["prior_action"] = list(self.prior_action) if self.prior_action is not None else None
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown training settings {unknown}")
        return cls(**dict(data))

    def differences(self, other: TrainConfig, ignore: tuple[str, ...] = ("steps", "out", "max_minutes")
                    ) -> dict[str, tuple]:
        """Settings (other than ``ignore``) whose values differ: ``{name: (self's, other's)}``."""
        a, b = self.as_dict(), other.as_dict()
        return {k: (a[k], b[k]) for k in a if k not in ignore and a[k] != b[k]}

    def command(self, steps: int | None = None) -> str:
        """The ``trajslam-bench train`` command line that runs this configuration.

        ``steps`` replaces ``--steps`` (the steps a time-limited run reached), and then the
        time limit is left out: the command reproduces the run that was made.
        """
        default = TrainConfig(self.level, self.scenario, self.steps, self.out)
        args = ["trajslam-bench", "train", self.level, self.scenario, "--steps", str(steps or self.steps),
                "--seed", str(self.seed), "--out", self.out]
        flags = {"name": "--name", "partner": "--partner", "reward": "--reward",
                 "collision_penalty": "--collision-penalty", "obstacle_scale": "--obstacle-scale",
                 "n_envs": "--n-envs", "batch_size": "--batch-size", "gamma": "--gamma", "tau": "--tau",
                 "learning_rate": "--lr", "learning_starts_episodes": "--learning-starts-episodes",
                 "policy_noise": "--policy-noise", "noise_clip": "--noise-clip", "policy_delay": "--policy-delay",
                 "action_noise": "--action-noise", "action_prior": "--action-prior", "train_freq": "--train-freq",
                 "gradient_steps": "--gradient-steps", "buffer_size": "--buffer-size",
                 "features_dim": "--features-dim", "eval_every": "--eval-every",
                 "eval_episodes": "--eval-episodes", "eval_seed": "--eval-seed",
                 "checkpoint_every": "--checkpoint-every", "torch_threads": "--threads"}
        for key, flag in flags.items():
            value = getattr(self, key)
            if value != getattr(default, key):
                args += [flag, str(value)]
        if self.max_minutes is not None and steps is None:
            args += ["--max-minutes", f"{self.max_minutes:g}"]
        if steps is not None and self.buffer_size is None and steps != self.steps:
            args += ["--buffer-size", str(self.steps)]
        for term, w in self.reward_weights.items():
            args += ["--reward-weight", f"{term}={w:g}"]
        if self.prior_action is not None:
            args += ["--prior-action", ",".join(f"{a:g}" for a in self.prior_action)]
        if self.net_arch != default.net_arch:
            args += ["--net-arch", ",".join(str(n) for n in self.net_arch)]
        if self.critic_encoder != default.critic_encoder:
            args += ["--separate-extractors"]
        for k, v in self.env_kwargs.items():
            args += ["--env-option", f"{k}={v}"]
        return shlex.join(args)
