"""A trained Stable-Baselines3 model as an agent of either level.

Learned baselines (a folder under ``baselines/`` with ``manifest.json`` and the model's
``.zip``) are built through this class: it loads the model once, checks that the model's
observation and action spaces are the ones its level observes now (the manifest's
observation-layout fingerprint, then the spaces themselves), and acts deterministically,
with actions that do not depend on the CPU (float64 and rounded:
:mod:`trajslam_bench.agents.inference`).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from trajslam_bench.contract import ACTION_DIMS, Agent, DecisionContext

__all__ = ["SB3Policy", "CheckpointError", "load_sb3_model", "ALGORITHMS"]

ALGORITHMS = ("td3", "sac", "ddpg", "ppo", "a2c")


class CheckpointError(ValueError):
    """A checkpoint that is missing, truncated, or made for another level or observation layout."""


def _algorithm_class(algo: str):
    import stable_baselines3 as sb3

    try:
        return getattr(sb3, algo.upper())
    except AttributeError:
        raise CheckpointError(f"unknown algorithm {algo!r}; one of {', '.join(ALGORITHMS)}") from None


def load_sb3_model(path: str | Path, algo: str = "td3", device: str = "cpu"):
    """Load a Stable-Baselines3 model, with errors that name the file and what is wrong with it.

    Raises:
        CheckpointError: missing file, not an SB3 zip (or truncated), wrong algorithm.
    """
    path = Path(path)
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
    try:
        return _algorithm_class(algo).load(str(path), device=device)
    except CheckpointError:
        raise
    except Exception as exc:
        raise CheckpointError(f"{path}: could not be loaded as a {algo.upper()} model: {type(exc).__name__}: {exc}") \
            from exc


def check_spaces(model, level: str, path: str | Path, config=None) -> None:
    """Raise :class:`CheckpointError` unless ``model`` observes and acts like a ``level`` agent."""
    from trajslam_bench.envs.episode import EpisodeConfig
    from trajslam_bench.envs.observations import high_level_space, low_level_space

    cfg = config or EpisodeConfig()
    expected = (high_level_space if level == "high" else low_level_space)(cfg.max_landmarks, cfg.lidar.n_rays)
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

    Raises:
        CheckpointError: the file is missing or damaged, or its model was trained for
            another level or observation layout.
    """

    def __init__(self, weights: str | Path, manifest: str | Path | None = None, level: str | None = None,
                 algo: str | None = None, deterministic: bool = True) -> None:
        super().__init__()
        info: dict[str, Any] = {}
        if manifest is not None:
            info = json.loads(Path(manifest).read_text())
        self.level = level or info.get("level")
        if self.level not in ("high", "low"):
            raise CheckpointError(f"{weights}: say which level the model plays (level='high' or 'low')")
        self.name = info.get("name", Path(weights).stem)
        self.algo = algo or info.get("algo", "td3")
        self.manifest = info
        self._check_fingerprint(weights, info)
        self.model = load_sb3_model(weights, self.algo)
        check_spaces(self.model, self.level, weights)
        self.deterministic = bool(deterministic)
        self._actor = None

    def _check_fingerprint(self, weights, info: dict) -> None:
        trained_on = info.get("observation_fingerprint")
        if trained_on is None:
            return
        from trajslam_bench.envs.episode import EpisodeConfig
        from trajslam_bench.envs.observations import observation_fingerprint

        now = observation_fingerprint(self.level, EpisodeConfig())
        if trained_on != now:
            raise CheckpointError(f"{weights}: trained on observation layout {trained_on}, the {self.level} level's "
                                  f"layout is now {now}; retrain it (the manifest's config says how)")

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        import torch

        if seed is not None:
            torch.manual_seed(int(seed) % (2**31))

    def act(self, observation, context: DecisionContext | None = None) -> np.ndarray:
        """The policy's action for ``observation`` (the level's Gymnasium observation)."""
        if self.deterministic:
            if self._actor is None:
                from trajslam_bench.agents.inference import CPUIndependentActor

                self._actor = CPUIndependentActor(self.model)
            return self._actor(observation)
        action, _ = self.model.predict(observation, deterministic=False)
        return np.asarray(action, dtype=float).reshape(-1)
