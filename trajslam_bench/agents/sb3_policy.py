"""A trained Stable-Baselines3 model as an agent of either level.

Learned baselines (a folder under ``baselines/`` with ``manifest.json`` and the model's
``.zip``) are built through this class: it checks the weights' SHA-256 against the
manifest's, checks that the model's observation and action spaces are the ones its level
observes now (the manifest's observation-layout fingerprint, then the spaces themselves),
loads the policy once and acts deterministically, with actions that do not depend on the
CPU (float64 and rounded: :mod:`trajslam_bench.agents.inference`).

**Loading runs no code from the file.** Stable-Baselines3's own ``load`` unpickles the
zip's ``data`` entry (cloudpickle), and a pickle can run anything. :func:`load_policy`
instead rebuilds the policy from plain values: the policy class from an allow-list
(:data:`POLICY_CLASSES`, named by the manifest's ``policy.class`` or the zip's plain JSON),
its keyword arguments from the plain JSON of ``data`` (classes among them only from
:data:`KWARG_CLASSES`), the spaces from the level, and the weights from ``policy.pth``
with ``torch.load(weights_only=True)``. A checkpoint that cannot be read that way (another
algorithm, a custom class, arguments that exist only as pickles) is refused unless the
caller trusts it (``trust_pickle=True``, ``--trust-pickle``, or
``TRAJSLAM_BENCH_TRUST_PICKLE=1``): then SB3's own load runs it, with a warning.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import warnings
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from trajslam_bench.contract import ACTION_DIMS, Agent, DecisionContext, Level, check_high_action

if TYPE_CHECKING:  # imported where first used: it pulls in torch
    from trajslam_bench.agents.inference import CPUIndependentActor

__all__ = ["SB3Policy", "CheckpointError", "load_sb3_model", "load_policy", "checkpoint_json", "check_json_spaces",
           "check_sha256", "ALGORITHMS", "POLICY_CLASSES", "KWARG_CLASSES", "TRUST_PICKLE_ENV"]

ALGORITHMS = ("td3", "sac", "ddpg", "ppo", "a2c")

TRUST_PICKLE_ENV = "TRAJSLAM_BENCH_TRUST_PICKLE"
"""Environment variable: ``1`` lets learned agents whose checkpoints need unpickling load (runs their code)."""

POLICY_CLASSES = {
    "trajslam_bench.agents.td3_policy:SharedEncoderTD3Policy",
    "stable_baselines3.td3.policies:TD3Policy",
    "stable_baselines3.td3.policies:MultiInputPolicy",
    "stable_baselines3.td3.policies:CnnPolicy",
}
"""Policy classes :func:`load_policy` builds (``module:name``): TD3's (and DDPG's, which shares them)."""

KWARG_CLASSES = {
    "trajslam_bench.agents.td3_policy.TrajSlamExtractor",
    "stable_baselines3.common.torch_layers.CombinedExtractor",
    "stable_baselines3.common.torch_layers.FlattenExtractor",
    "stable_baselines3.common.torch_layers.NatureCNN",
    "torch.nn.modules.activation.ReLU", "torch.nn.modules.activation.Tanh", "torch.nn.modules.activation.ELU",
    "torch.nn.modules.activation.LeakyReLU", "torch.nn.modules.activation.SiLU", "torch.nn.modules.activation.GELU",
}
"""Classes a policy's keyword arguments may name (a feature extractor, an activation)."""

_SAFE_ALGORITHMS = ("td3", "ddpg")
_CLASS_REPR = re.compile(r"^<class '([\w.]+)'>$")


class CheckpointError(ValueError):
    """A checkpoint that is missing, truncated, or made for another level or observation layout."""


def _algorithm_class(algo: str):
    import stable_baselines3 as sb3

    try:
        return getattr(sb3, algo.upper())
    except AttributeError:
        raise CheckpointError(f"unknown algorithm {algo!r}; one of {', '.join(ALGORITHMS)}") from None


def load_sb3_model(path: str | Path, algo: str = "td3", device: str = "cpu"):
    """Load a Stable-Baselines3 model with SB3's own ``load``, with errors that name the file.

    **This unpickles the file's ``data`` entry, which can run any code**: use it only on a
    file you made or trust (the training command resumes its own run folder's model with
    SB3's load); learned agents load with :func:`load_policy`.

    Raises:
        CheckpointError: missing file, not an SB3 zip (or truncated), wrong algorithm.
    """
    path = Path(path)
    _check_zip(path)
    try:
        return _algorithm_class(algo).load(str(path), device=device)
    except CheckpointError:
        raise
    except Exception as exc:
        raise CheckpointError(f"{path}: could not be loaded as a {algo.upper()} model: {type(exc).__name__}: {exc}") \
            from exc


def check_sha256(path: str | Path, expected: str | None) -> None:
    """Refuse weights whose SHA-256 is not the manifest's (before anything of them is read).

    Raises:
        CheckpointError: the hashes differ (the message names both).
    """
    if not expected:
        return
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    if h.hexdigest() != expected:
        raise CheckpointError(f"{path}: its SHA-256 is {h.hexdigest()}, the manifest says {expected}: the weights "
                              f"changed after they were registered; register them again")


def checkpoint_json(path: str | Path) -> dict:
    """The plain JSON of an SB3 zip's ``data`` entry (nothing in it is unpickled).

    Raises:
        CheckpointError: missing file, not an SB3 zip (or truncated), damaged archive.
    """
    path = Path(path)
    _check_zip(path)
    with zipfile.ZipFile(path) as zf:
        try:
            return json.loads(zf.read("data"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise CheckpointError(f"{path}: its 'data' entry is not JSON: {exc}") from exc


def _check_zip(path: Path) -> None:
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    if not zipfile.is_zipfile(path):
        raise CheckpointError(f"{path}: not a Stable-Baselines3 checkpoint (not a zip archive; truncated?)")
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if "data" not in names or "policy.pth" not in names:
                raise CheckpointError(f"{path}: not a Stable-Baselines3 checkpoint (no 'data' or 'policy.pth' inside)")
            bad = zf.testzip()
            if bad is not None:
                raise CheckpointError(f"{path}: the archive is damaged ({bad} fails its checksum)")
    except zipfile.BadZipFile as exc:
        raise CheckpointError(f"{path}: damaged archive: {exc}") from exc


def _expected_spaces(level: str, config=None):
    from trajslam_bench.envs.episode import EpisodeConfig
    from trajslam_bench.envs.observations import high_level_space, low_level_space

    cfg = config or EpisodeConfig()
    if level == "high":
        return high_level_space(cfg.max_landmarks, cfg.lidar.n_rays, grid_view=cfg.grid_view)
    return low_level_space(cfg.max_landmarks, cfg.lidar.n_rays)


def trained_config(manifest: Mapping[str, Any] | None):
    """The episode settings a checkpoint's observations were built with, as far as they matter here.

    Only the grid view is taken from the manifest's training ``config.env_kwargs``, and only
    one a learned high level can play any track with: the tracks' own (``egocentric``) or
    map channels it draws from its decision context (:data:`~trajslam_bench.envs.config.MAP_VIEWS`).
    Every other observation setting must be the default, which the layout fingerprint
    checks (the way the action is read is :func:`trained_high_action`).
    """
    from trajslam_bench.envs.config import MAP_VIEWS
    from trajslam_bench.envs.episode import EpisodeConfig

    env = ((manifest or {}).get("config") or {}).get("env_kwargs") or {}
    view = env.get("grid_view", "egocentric")
    playable = isinstance(view, str) and (view == "egocentric" or view in MAP_VIEWS)
    return EpisodeConfig(grid_view=view) if playable else EpisodeConfig()


def trained_high_action(manifest: Mapping[str, Any] | None) -> str:
    """How a checkpoint's high-level actions are read: the manifest's training ``config.high_action``."""
    action = ((manifest or {}).get("config") or {}).get("high_action", "polar")
    try:
        return check_high_action(action)
    except ValueError as exc:
        raise CheckpointError(f"its manifest: {exc}") from None


def check_json_spaces(data: dict, level: str, path: str | Path, config=None) -> None:
    """:func:`check_spaces` on the plain JSON of a checkpoint (:func:`checkpoint_json`), loading nothing.

    Raises:
        CheckpointError: the observation or action space is not the level's (or is unreadable).
    """
    expected = _expected_spaces(level, config)
    other = "low" if level == "high" else "high"
    text = (data.get("observation_space") or {}).get("spaces")
    if not isinstance(text, str):
        raise CheckpointError(f"{path}: its observation space is not a dictionary of boxes; not a {level}-level model")
    keys = re.findall(r"'(\w+)': \w+\(", text)
    if set(keys) != set(expected.spaces):
        hint = f"; it is a {other}-level model" if set(keys) == set(_expected_spaces(other, config).spaces) else ""
        raise CheckpointError(f"{path}: observation keys {sorted(keys)} are not the {level} level's "
                              f"{sorted(expected.spaces)}{hint}")
    if text != str(expected.spaces):
        raise CheckpointError(f"{path}: observation spaces {text} are not the {level} level's {expected.spaces} "
                              f"(another observation layout)")
    act = data.get("action_space") or {}
    n = ACTION_DIMS[level]
    if act.get("_shape") != [n] or act.get("dtype") != "float32":
        raise CheckpointError(f"{path}: action shape {act.get('_shape')}, a {level}-level action is ({n},)")


def _needs_pickle(path, what: str) -> CheckpointError:
    return CheckpointError(f"{path}: {what}, which only unpickling the file (running code from it) could give; "
                           f"load it only if you trust where it came from: --trust-pickle "
                           f"(or {TRUST_PICKLE_ENV}=1)")


def _plain(value, path, where: str):
    if value is None or isinstance(value, (bool, int, float)):
        return value
    if isinstance(value, str):
        m = _CLASS_REPR.match(value)
        if m is None:
            if value.startswith("<"):
                raise _needs_pickle(path, f"policy argument {where} is {value}")
            return value
        if m.group(1) not in KWARG_CLASSES:
            raise _needs_pickle(path, f"policy argument {where} names the class {m.group(1)} (not allowed)")
        import importlib

        module, _, name = m.group(1).rpartition(".")
        return getattr(importlib.import_module(module), name)
    if isinstance(value, list):
        return [_plain(v, path, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        if ":serialized:" in value:
            raise _needs_pickle(path, f"policy argument {where} is a pickled {value.get(':type:', 'object')}")
        return {k: _plain(v, path, f"{where}.{k}") for k, v in value.items()}
    raise _needs_pickle(path, f"policy argument {where} is a {type(value).__name__}")


def _policy_class(data: dict, manifest: dict, path):
    import importlib

    named = (manifest.get("policy") or {}).get("class") if isinstance(manifest.get("policy"), dict) else None
    if named is None:
        entry = data.get("policy_class") or {}
        module = entry.get("__module__")
        m = re.match(r"<function (\w+)\.__init__ at ", str(entry.get("__init__", "")))
        if not module or m is None:
            raise _needs_pickle(path, "its policy class is named only inside a pickle")
        named = f"{module}:{m.group(1)}"
    if named not in POLICY_CLASSES:
        raise _needs_pickle(path, f"its policy class {named} is not one this suite builds "
                                  f"({', '.join(sorted(POLICY_CLASSES))})")
    module, _, name = named.partition(":")
    return getattr(importlib.import_module(module), name)


def load_policy(path: str | Path, level: str, algo: str = "td3", manifest: dict | None = None, device: str = "cpu"):
    """Rebuild a checkpoint's policy without unpickling anything (see the module docstring).

    Args:
        path: the SB3 ``.zip``.
        level: the level it must play (its spaces are checked first).
        algo: the algorithm that trained it (TD3 or DDPG: their policies).
        manifest: the baseline's manifest (its ``policy.class`` names the policy class).

    Returns:
        The SB3 policy (``predict``, ``observation_space``, ``action_space``), in evaluation mode.

    Raises:
        CheckpointError: damaged, made for another level or layout, or it needs unpickling.
    """
    import torch

    path = Path(path)
    data = checkpoint_json(path)
    config = trained_config(manifest)
    check_json_spaces(data, level, path, config)
    if algo.lower() not in _SAFE_ALGORITHMS:
        raise _needs_pickle(path, f"a {algo.upper()} policy is not rebuilt from plain values here")
    cls = _policy_class(data, dict(manifest or {}), path)
    kwargs = {k: v for k, v in (data.get("policy_kwargs") or {}).items() if k not in (":type:", ":serialized:")}
    kwargs = _plain(kwargs, path, "policy_kwargs")
    space = _expected_spaces(level, config)
    from gymnasium import spaces

    n = ACTION_DIMS[level]
    action_space = spaces.Box(-1.0, 1.0, (n,), dtype=np.float32)
    lr = float(data.get("learning_rate", 1e-3)) if isinstance(data.get("learning_rate"), (int, float)) else 1e-3
    try:
        policy = cls(space, action_space, lambda _: lr, **kwargs)
    except Exception as exc:
        raise CheckpointError(f"{path}: could not build its {cls.__name__} from {kwargs}: {type(exc).__name__}: "
                              f"{exc}") from exc
    with zipfile.ZipFile(path) as zf, zf.open("policy.pth") as fh:
        import io

        try:
            state = torch.load(io.BytesIO(fh.read()), map_location=device, weights_only=True)
        except Exception as exc:
            raise _needs_pickle(path, f"its policy.pth is not plain tensors ({type(exc).__name__}: {exc})") from exc
    try:
        policy.load_state_dict(state)
    except (RuntimeError, TypeError) as exc:
        raise CheckpointError(f"{path}: its weights do not fit a {cls.__name__} built from {kwargs}: {exc}") from exc
    policy = policy.to(device)
    policy.set_training_mode(False)
    return policy


def trust_pickle_default() -> bool:
    """Whether ``$TRAJSLAM_BENCH_TRUST_PICKLE`` lets checkpoints be unpickled."""
    return os.environ.get(TRUST_PICKLE_ENV, "") == "1"


def check_spaces(model, level: str, path: str | Path, config=None) -> None:
    """Raise :class:`CheckpointError` unless ``model`` observes and acts like a ``level`` agent."""
    from trajslam_bench.envs.episode import EpisodeConfig
    from trajslam_bench.envs.observations import high_level_space, low_level_space

    cfg = config or EpisodeConfig()
    expected = _expected_spaces(level, cfg)
    got = model.observation_space
    if getattr(got, "spaces", None) is None or set(got.spaces) != set(expected.spaces):
        other = "low" if level == "high" else "high"
        other_space = (high_level_space if other == "high" else low_level_space)(cfg.max_landmarks, cfg.lidar.n_rays)
        hint = (f"; it is a {other}-level model" if getattr(got, "spaces", None) is not None
                and set(got.spaces) == set(other_space.spaces) else "")
        raise CheckpointError(f"{path}: observation keys {sorted(getattr(got, 'spaces', {}) or [])} are not the "
                              f"{level} level's {sorted(expected.spaces)}{hint}")
    for key, box in expected.spaces.items():
        g = got.spaces[key]
        if g.shape != box.shape or g.dtype != box.dtype:
            raise CheckpointError(f"{path}: observation {key!r} is {g.shape} {g.dtype}, the {level} level's is "
                                  f"{box.shape} {box.dtype} (another observation layout)")
    act = model.action_space
    n = ACTION_DIMS[level]
    if getattr(act, "shape", None) != (n,):
        raise CheckpointError(f"{path}: action shape {getattr(act, 'shape', None)}, a {level}-level action is ({n},)")


class SB3Policy(Agent):
    """A trained Stable-Baselines3 policy acting deterministically at its level.

    Args:
        weights: the model's ``.zip``.
        manifest: its ``manifest.json`` (gives the level, the algorithm and the
            observation-layout fingerprint it was trained on), or ``None`` with ``level``.
        level: the level, when there is no manifest.
        algo: the algorithm, when there is no manifest (default ``td3``).
        deterministic: act without exploration noise (default), through
            :class:`~trajslam_bench.agents.inference.CPUIndependentActor`: the same actions
            on every CPU.
        trust_pickle: allow a checkpoint that only unpickling can load (it can run code;
            default ``$TRAJSLAM_BENCH_TRUST_PICKLE`` is ``1``).

    Raises:
        CheckpointError: the file is missing or damaged, its SHA-256 is not the manifest's,
            its model was trained for another level or observation layout, or it needs
            unpickling and is not trusted.
    """

    def __init__(self, weights: str | Path, manifest: str | Path | None = None, level: str | None = None,
                 algo: str | None = None, deterministic: bool = True, trust_pickle: bool | None = None) -> None:
        super().__init__()
        info: dict[str, Any] = {}
        if manifest is not None:
            info = json.loads(Path(manifest).read_text())
        played = level or info.get("level")
        if played not in ("high", "low"):
            raise CheckpointError(f"{weights}: say which level the model plays (level='high' or 'low')")
        self.level = cast(Level, played)
        self.name = info.get("name", Path(weights).stem)
        self.algo = algo or info.get("algo", "td3")
        self.manifest = info
        self.grid_view = trained_config(info).grid_view if self.level == "high" else None
        self.high_action = trained_high_action(info) if self.level == "high" else "polar"
        check_sha256(weights, info.get("sha256"))  # before any byte of the weights is interpreted
        self._check_fingerprint(weights, info)
        trust = trust_pickle_default() if trust_pickle is None else bool(trust_pickle)
        try:
            self.model = load_policy(weights, self.level, self.algo, info)
        except CheckpointError as exc:
            if not (trust and "--trust-pickle" in str(exc)):
                raise
            warnings.warn(f"{weights}: unpickling it as trusted (it can run code): {exc}", RuntimeWarning,
                          stacklevel=2)
            self.model = load_sb3_model(weights, self.algo)
            check_spaces(self.model, self.level, weights, trained_config(info))
        self.deterministic = bool(deterministic)
        self._actor: CPUIndependentActor | None = None

    def _check_fingerprint(self, weights, info: dict) -> None:
        trained_on = info.get("observation_fingerprint")
        if trained_on is None:
            return
        from trajslam_bench.envs.observations import observation_fingerprint

        config = trained_config(info)
        now = observation_fingerprint(self.level, config, self.high_action)
        if trained_on != now:
            view = f" with grid view {config.grid_view!r}" if self.level == "high" else ""
            raise CheckpointError(f"{weights}: trained on observation layout {trained_on}, the {self.level} level's "
                                  f"layout{view} is now {now}; retrain it (the manifest's config says how)")

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        import torch

        if seed is not None:
            torch.manual_seed(int(seed) % (2**31))

    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """The policy's action for ``observation`` (the level's Gymnasium observation).

        A policy trained on goal actions (``high_action="goal"`` or ``"world-goal"``) returns
        the polar action its goal plans to (:func:`~trajslam_bench.agents.map_goal.goal_to_action`),
        which every track's episodes take.
        """
        from trajslam_bench.envs.config import MAP_VIEWS

        needs = [why for why, on in (("observes map channels it draws", self.grid_view in MAP_VIEWS),
                                     ("plans its goals on the map", self.high_action != "polar")) if on]
        if needs and context is None:
            raise ValueError(f"{self.name} {' and '.join(needs)} from the decision context; pass the context")
        if self.grid_view in MAP_VIEWS:
            from trajslam_bench.envs.observations import context_grid

            observation = {**observation, "grid": context_grid(context, grid_view=self.grid_view)}
        action = self.policy_action(observation)
        if self.high_action != "polar":
            from trajslam_bench.agents.map_goal import goal_to_action

            return goal_to_action(cast(DecisionContext, context), action, self.high_action).action
        return action

    def policy_action(self, observation) -> np.ndarray:
        """The policy's own action for an observation it reads as it is (a goal policy's goal, unplanned)."""
        if self.deterministic:
            if self._actor is None:
                from trajslam_bench.agents.inference import CPUIndependentActor

                self._actor = CPUIndependentActor(self.model)
            return self._actor(observation)
        action, _ = self.model.predict(observation, deterministic=False)
        return np.asarray(action, dtype=float).reshape(-1)
