"""What a training run is: level, scenario, reward, partner, budget, seeds and TD3 hyper-parameters.

A :class:`TrainConfig` is written into every checkpoint and into the manifest of the
trained agent, and :meth:`TrainConfig.command` turns it back into the training command
that reproduces it. Hyper-parameters default to the thesis's Table 5.3 (with the learning
rate its later experiments use, 0.0004375).
"""

from __future__ import annotations

import shlex
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, TypedDict
from collections.abc import Mapping

from trajslam_bench.contract import DEFAULT_PARTNER, HIGH_ACTIONS, check_high_action
from trajslam_bench.seeding import TEST_SEEDS
from trajslam_bench.training.options import attributes_doc, floats, ints, positive, setting, to_arguments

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

    Each field is declared with its documentation and command-line option
    (:func:`~trajslam_bench.training.options.setting`): ``trajslam-bench train --help`` prints
    them, and the ``Attributes`` section below is written from them.
    """

    level: str = setting(doc="the level to train: low (trajectories) or high (sensing locations)",
                         kind="positional", choices=("low", "high"))
    scenario: str = setting(doc="the training scenario (see `trajslam-bench scenarios`), or several joined by + "
                                 "(wall-1+walls-5+maze: each episode one of them)", kind="positional")
    steps: int = setting(doc="environment steps (decisions) to train for, over all environments", type=positive)
    out: str = setting(doc="output folder: model.zip, manifest.json, curves, logs, checkpoints "
                           "(baselines/NAME-LEVEL makes it a baseline)")
    seed: int = setting(1, doc="protocol seed whose episode sequence training plays (the thesis used 1; never a "
                               "test seed)", type=int, always=True)
    name: str = setting("td3", doc="the agent's registry name (--low NAME / --high NAME)")
    partner: str | None = setting(None, doc="the agent at the other level (default: DEFAULT_PARTNER, "
                                            "nearest-landmark for low, shortest-path for high)")
    reward: str | None = setting(None, doc="reward terms joined by '+' (trajslam_bench.envs.rewards): low c1, c2, "
                                           "rmse, obstacle (default c2); high landmarks, new-landmarks, explored "
                                           "(default landmarks)")
    reward_weights: dict[str, float] = setting(doc="weight of one reward term (repeatable; default 1 each)",
                                               flag="--reward-weight", kind="pairs", metavar="TERM=W",
                                               default_factory=dict)
    collision_penalty: float | None = setting(None, doc="reward of a collision (default the level's: -2000 low, "
                                                        "-200 high; 0 turns it off)", type=float)
    obstacle_scale: float = setting(0.05, doc="length scale (m) of the low level's obstacle term", type=float)
    n_envs: int = setting(2, doc="environments stepped in parallel, one process each", type=positive)
    batch_size: int = setting(TABLE_5_3["batch_size"], doc="minibatch size (Table 5.3)", type=positive)
    gamma: float = setting(TABLE_5_3["gamma"], doc="discount (Table 5.3)", type=float)
    tau: float = setting(TABLE_5_3["tau"], doc="target update rate (Table 5.3)", type=float)
    learning_rate: float = setting(TABLE_5_3["learning_rate"], doc="learning rate (thesis 5.2)", flag="--lr",
                                   type=float)
    learning_starts_episodes: int = setting(TABLE_5_3["learning_starts_episodes"],
                                            doc="episodes of random actions (of n_trajectories steps each) before "
                                                "learning (Table 5.3)", type=int)
    policy_noise: float = setting(TABLE_5_3["policy_noise"], doc="target policy smoothing noise (Table 5.3)",
                                  type=float)
    noise_clip: float = setting(TABLE_5_3["noise_clip"], doc="clip of the target policy smoothing noise",
                                type=float)
    policy_delay: int = setting(TABLE_5_3["policy_delay"], doc="critic updates per actor update", type=positive)
    action_noise: float = setting(TABLE_5_3["action_noise"], doc="standard deviation of the Gaussian exploration "
                                                                 "noise", type=float)
    action_prior: float = setting(0.0, doc="weight of the actor's pull towards --prior-action, scaled by mean |Q| "
                                           "as in TD3+BC (0: plain TD3). The actor maximises Q(s, a) - action_prior "
                                           "* mean|Q| * mean((a - prior)^2): early in training, while the critic is "
                                           "still poor, a deterministic actor otherwise runs to a corner of the "
                                           "action box and the data it then collects cannot tell the critic better",
                                  type=float)
    action_prior_steps: int | None = setting(None, doc="environment steps after which the prior is switched off, "
                                                       "once the critic is warm (default: never; the prior "
                                                       "stays on)", type=positive)
    prior_action: tuple[float, ...] | None = setting(None, doc="the action the prior pulls towards, comma-separated "
                                                               "(default zeros: the straight line at the low level, "
                                                               "straight ahead at mid distance at the high level)",
                                                     type=floats, kind="list")
    train_freq: int = setting(1, doc="environment steps (per environment) between gradient phases", type=positive)
    gradient_steps: int | None = setting(None, doc="gradient steps per gradient phase (default: one per decision, "
                                                   "n_envs x train_freq, so that stepping more environments at once "
                                                   "leaves the updates per decision as they are)", type=positive)
    buffer_size: int | None = setting(None, doc="replay buffer capacity (default: --steps, everything is kept)",
                                      type=positive)
    features_dim: int = setting(128, doc="width of the extractor's joining layer "
                                         "(trajslam_bench.agents.td3_policy)", type=positive)
    grid_pool: int = setting(1, doc="high level: 2 averages the grid view over 2 x 2 cells before a first "
                                    "convolution of half the kernel and stride (a quarter of the work of the "
                                    "layer that dominates a gradient step; the later layers' shapes unchanged); "
                                    "1 is the thesis's network", type=positive)
    net_arch: tuple[int, ...] = setting((128, 128), doc="hidden layers of the actor and critic heads", type=ints,
                                        kind="list")
    high_action: str = setting("polar", doc="high level: how the action is read: 'polar' (the thesis's sensing "
                                            "location around the robot), 'goal' (a long-term goal on the map in the "
                                            "robot's frame, planned to through the known free space) or "
                                            "'world-goal' (the same in the world's frame, the picture of "
                                            "--env-option grid_view=world-maps)",
                               choices=HIGH_ACTIONS)
    critic_encoder: bool = setting(True, doc="give actor and critic their own extractors (default: the actor "
                                             "reads the critic's)", flag="--separate-extractors", kind="off-switch")
    overlap: bool = setting(False, doc="step the environments in their own processes while the learner runs the "
                                       "previous decision's gradient steps, so the environments and the learner "
                                       "use two cores at once; each action then comes from the policy one "
                                       "gradient phase older than without it (the updates themselves see the same "
                                       "replay data)", kind="switch")
    eval_every: int = setting(2000, doc="steps between held-out evaluations", type=positive)
    eval_episodes: int = setting(10, doc="episodes per held-out evaluation", type=positive)
    eval_seed: int = setting(7, doc="protocol seed of the held-out evaluation episodes", type=int)
    checkpoint_every: int = setting(1000, doc="steps between checkpoints (model, replay buffer, logs)",
                                    type=positive)
    keep_models: bool = setting(False, doc="also keep every checkpoint's model as models/step-N.zip (a checkpoint "
                                           "folder keeps only the latest, with its replay buffer), so that "
                                           "`trajslam-bench select` can choose among them once the run is done",
                                kind="switch")
    torch_threads: int = setting(1, doc="torch threads of the learner process", flag="--threads", type=positive)
    max_minutes: float | None = setting(None, doc="stop after this much training wall time (over all sessions of "
                                                  "the run) even if --steps are not done; the manifest then records "
                                                  "the steps reached", type=float)
    env_kwargs: dict[str, Any] = setting(doc="an EpisodeConfig field for the environments, e.g. n_trajectories=10 "
                                             "(repeatable)", flag="--env-option", kind="pairs", metavar="KEY=VALUE",
                                         default_factory=dict)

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
        for term, weight in dict(self.reward_weights).items():
            if isinstance(weight, bool) or not isinstance(weight, (int, float)):
                raise ValueError(f"--reward-weight {term}: the weight must be a number, got {weight!r}")
        self.reward_weights = {str(k): float(v) for k, v in dict(self.reward_weights).items()}
        for name in ("steps", "n_envs", "batch_size", "policy_delay", "train_freq", "gradient_steps", "eval_every",
                     "eval_episodes", "checkpoint_every", "torch_threads", "features_dim", "action_prior_steps"):
            if getattr(self, name) is not None and int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.grid_pool not in (1, 2):
            raise ValueError(f"grid_pool must be 1 or 2, got {self.grid_pool!r}")
        if self.grid_pool != 1 and self.level != "high":
            raise ValueError("grid_pool applies to the high level's grid view; the low level has no grid")
        if check_high_action(self.high_action) != "polar" and self.level != "high":
            raise ValueError("high_action applies to the high level; the low level's action is a trajectory")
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
    def gradient_steps_per_phase(self) -> int:
        """Gradient steps after each ``train_freq`` steps of every environment (resolves the default)."""
        if self.gradient_steps is not None:
            return int(self.gradient_steps)
        return int(self.n_envs) * int(self.train_freq)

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
            if self.high_action != "polar":
                kw["high_action"] = self.high_action
            if self.collision_penalty is not None:
                kw["collision_penalty_high"] = float(self.collision_penalty)
        return kw

    def hyperparameters(self) -> dict[str, Any]:
        """The TD3 settings (for manifests and logs)."""
        keys = ("batch_size", "gamma", "tau", "learning_rate", "learning_starts_episodes", "policy_noise",
                "noise_clip", "policy_delay", "action_noise", "action_prior", "action_prior_steps", "prior_action",
                "train_freq", "gradient_steps", "buffer_size",
                "features_dim", "net_arch", "critic_encoder", "n_envs", "overlap", "grid_pool", "high_action")
        out = {k: getattr(self, k) for k in keys}
        out["net_arch"] = list(self.net_arch)
        out["prior_action"] = list(self.prior_action) if self.prior_action is not None else None
        out["buffer_size"] = int(self.buffer_size or self.steps)
        out["gradient_steps"] = self.gradient_steps_per_phase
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

    def differences(self, other: TrainConfig,
                    ignore: tuple[str, ...] = ("steps", "out", "max_minutes", "keep_models")) -> dict[str, tuple]:
        """Settings (other than ``ignore``) whose values differ: ``{name: (self's, other's)}``.

        The default ``ignore`` holds what a resumed run may change: none of it changes what is learnt.
        """
        a, b = self.as_dict(), other.as_dict()
        # a checkpoint written before the default resolved it holds the number it meant
        a["gradient_steps"], b["gradient_steps"] = self.gradient_steps_per_phase, other.gradient_steps_per_phase
        return {k: (a[k], b[k]) for k in a if k not in ignore and a[k] != b[k]}

    def command(self, steps: int | None = None) -> str:
        """The ``trajslam-bench train`` command line that runs this configuration.

        ``steps`` replaces ``--steps`` (the steps a time-limited run reached), and then the
        time limit is left out and the buffer size kept: the command reproduces the run
        that was made.
        """
        config = self
        if steps is not None:
            buffer = self.buffer_size if self.buffer_size is not None or steps == self.steps else self.steps
            config = replace(self, steps=steps, max_minutes=None, buffer_size=buffer)
        return shlex.join(["trajslam-bench", "train", *to_arguments(config)])


TrainConfig.__doc__ = (TrainConfig.__doc__ or "").rstrip() + attributes_doc(TrainConfig)
