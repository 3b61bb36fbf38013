"""``trajslam-bench register``: turn a trained Stable-Baselines3 model into a baseline.

The checkpoint's level and spaces are checked from its plain JSON first, then its policy is
rebuilt without unpickling anything (:func:`~trajslam_bench.agents.sb3_policy.load_policy`;
a checkpoint that needs unpickling is refused unless ``trust_pickle``), then it is copied
with a ``manifest.json`` (the weights' SHA-256, the policy class) into
``baselines/NAME-LEVEL/`` of the working directory, where the registry finds it when a
command runs from that folder (``make_agent(level, NAME)``, ``--high NAME`` / ``--low
NAME``, the leaderboard; see :func:`trajslam_bench.registry.baseline_dirs`).

A checkpoint that ``trajslam-bench train`` wrote comes with the run's ``manifest.json``; given
it (``training_manifest``), the baseline keeps its training ``config`` and ``command``, so a
policy trained on another grid view or action (map channels, goals on the map) is checked
against that layout and plays as it was trained.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import shutil
from pathlib import Path
from typing import Any
from collections.abc import Mapping

import warnings

from trajslam_bench.agents.sb3_policy import (CheckpointError, check_json_spaces, check_spaces, checkpoint_json,
                                              load_policy, load_sb3_model, trained_config, trained_high_action)
from trajslam_bench.io import atomic_write_text, git_commit, strict_json
from trajslam_bench.envs.observations import observation_fingerprint

__all__ = ["register_checkpoint", "training_manifest_beside", "DEFAULT_BASELINES"]

DEFAULT_BASELINES = Path("baselines")


def register_checkpoint(name: str, level: str, checkpoint: str | Path, *, algo: str = "td3",
                        out: str | Path = DEFAULT_BASELINES, description: str = "",
                        extra: Mapping[str, Any] | None = None, overwrite: bool = False,
                        trust_pickle: bool = False, training_manifest: str | Path | None = None) -> Path:
    """Validate ``checkpoint`` for ``level`` and write it as the baseline ``name``; the manifest's path.

    ``trust_pickle`` lets a checkpoint that only SB3's own (unpickling, code-running) load
    can read be registered, with a warning; its level and spaces are still checked first.
    ``training_manifest`` is the ``manifest.json`` of the training run that wrote it: its
    grid view, action reading and policy class are then the ones checked and kept.

    Raises:
        CheckpointError: the file is missing or damaged, its spaces are not the level's (or
            its training's), the training manifest is of another level or names another
            observation layout than its config gives, or it needs unpickling and
            ``trust_pickle`` is not given.
        ValueError: bad name or level, or the folder exists (and not ``overwrite``).
    """
    if level not in ("high", "low"):
        raise ValueError(f"--level must be 'high' or 'low', got {level!r}")
    if not name or any(c.isspace() or c in "/\\" for c in name):
        raise ValueError(f"NAME must be a non-empty word without spaces or slashes, got {name!r}")
    checkpoint = Path(checkpoint)
    data = checkpoint_json(checkpoint)
    trained = _training(training_manifest, level) if training_manifest is not None else {}
    config = trained_config(trained)
    high_action = trained_high_action(trained) if level == "high" else "polar"
    fingerprint = observation_fingerprint(level, config, high_action)
    if trained.get("observation_fingerprint", fingerprint) != fingerprint:
        raise CheckpointError(f"{training_manifest}: trained on observation layout "
                              f"{trained['observation_fingerprint']}, but a {level}-level agent with its grid "
                              f"view and action observes {fingerprint} (it changed another observation "
                              "setting, which the tracks do not)")
    check_json_spaces(data, level, checkpoint, config)  # the wrong level is refused before any weight is read
    policy_class = None
    try:
        policy = load_policy(checkpoint, level, algo, trained or None)
        policy_class = f"{type(policy).__module__}:{type(policy).__qualname__}"
    except CheckpointError as exc:
        if not (trust_pickle and "--trust-pickle" in str(exc)):
            raise
        warnings.warn(f"{checkpoint}: unpickling it as trusted (it can run code): {exc}", RuntimeWarning,
                      stacklevel=2)
        check_spaces(load_sb3_model(checkpoint, algo), level, checkpoint, config)
    folder = Path(out) / f"{name}-{level}"
    if folder.exists() and not overwrite:
        raise ValueError(f"{folder} exists; pass --overwrite to replace the baseline {name!r}")
    folder.mkdir(parents=True, exist_ok=True)
    weights = folder / "model.zip"
    if checkpoint.resolve() != weights.resolve():
        shutil.copyfile(checkpoint, weights)
    sha = hashlib.sha256(weights.read_bytes()).hexdigest()
    manifest = {
        "name": name, "level": level, "algo": algo, "weights": weights.name, "sha256": sha,
        "description": description or f"learned {algo.upper()} policy",
        "observation_fingerprint": fingerprint,
        "registered": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
        "registered_from": str(checkpoint), "commit": git_commit(),
        **({"policy": {"class": policy_class}} if policy_class else {}),
        # how it was trained: the grid view and action reading it plays with, and the command
        **{k: trained[k] for k in ("config", "command", "steps", "seed") if k in trained},
        **dict(extra or {}),
    }
    path = atomic_write_text(folder / "manifest.json", json.dumps(strict_json(manifest), indent=1) + "\n")
    return path


def training_manifest_beside(checkpoint: str | Path) -> Path | None:
    """The ``manifest.json`` beside ``checkpoint`` if ``trajslam-bench train`` wrote it (a config and a command).

    A model that ``train --keep-models`` kept (``RUN/models/step-N.zip``) has its run's manifest.
    """
    folder = Path(checkpoint).parent
    beside = folder / "manifest.json"
    if not beside.is_file() and folder.name == "models":
        beside = folder.parent / "manifest.json"
    if not beside.is_file():
        return None
    try:
        return beside if "command" in _read_training(beside) else None
    except CheckpointError:
        return None


def _read_training(path: str | Path) -> dict:
    try:
        info = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: not a readable training manifest ({type(exc).__name__}: {exc})") from None
    if not isinstance(info, dict) or not isinstance(info.get("config"), dict):
        raise CheckpointError(f"{path}: not a training manifest (no 'config'; `trajslam-bench train` writes one)")
    return info


def _training(path: str | Path, level: str) -> dict:
    """The training run's manifest at ``path``, checked to be one of ``level``."""
    info = _read_training(path)
    if info.get("level", level) != level:
        raise CheckpointError(f"{path}: the training of a {info.get('level')}-level agent, not a {level}-level one")
    return info
