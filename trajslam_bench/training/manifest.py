"""The ``manifest.json`` of a trained agent: what the registry needs to load it, and how it was trained."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

from trajslam_bench.io import atomic_write_text, git_commit, strict_json
from trajslam_bench.fingerprint import environment_fingerprint
from trajslam_bench.training.callbacks import BEST_MODEL
from trajslam_bench.training.checkpoints import utc_now
from trajslam_bench.training.config import TrainConfig

__all__ = ["write_manifest", "throughput"]

POLICY_CLASS = "trajslam_bench.agents.td3_policy:SharedEncoderTD3Policy"
"""The policy class every trained agent's manifest names (the pickle-free loader builds it)."""


def throughput(config: TrainConfig, timing: dict[str, float], steps: int, wall: float) -> dict[str, Any]:
    """Steps per second overall and in the environments alone, and the share and cost of gradient steps."""
    rollout_s, train_s = float(timing.get("rollout_s", 0.0)), float(timing.get("train_s", 0.0))
    out: dict[str, Any] = {
        "steps_per_s_overall": steps / wall if wall > 0 else None,
        "steps_per_s_env_only": steps / rollout_s if rollout_s > 0 else None,
        "share_of_time_in_gradient_updates": train_s / (train_s + rollout_s) if train_s + rollout_s > 0 else None,
        "rollout_s": rollout_s, "train_s": train_s}
    phases = max(steps - config.learning_starts, 0) // (config.n_envs * config.train_freq)
    grad_steps = phases * config.gradient_steps_per_phase
    out["gradient_steps"] = int(grad_steps)
    out["ms_per_gradient_step"] = 1000.0 * train_s / grad_steps if grad_steps else None
    return out


def write_manifest(config: TrainConfig, out: Path, model_path: Path, model: Any, monitor: Any, final: dict,
                   wall: float, curve: Path) -> Path:
    """Write ``out/manifest.json`` for the model saved at ``model_path``.

    Args:
        config: the run.
        out: its output folder.
        model_path: the saved model (its SHA-256 goes into the manifest).
        model: the trained model (step count, parameter count).
        monitor: the run's :class:`~trajslam_bench.training.callbacks.TrainingMonitor`
            (episodes, timing, commit, why it stopped).
        final: the last held-out evaluation.
        wall: training wall time (s).
        curve: the learning-curve picture.
    """
    import stable_baselines3
    import torch

    from trajslam_bench.envs.episode import EpisodeConfig
    from trajslam_bench.envs.observations import observation_fingerprint
    from trajslam_bench.envs.rewards import parse_reward

    sha = hashlib.sha256(model_path.read_bytes()).hexdigest()
    if config.reward is None:  # TrainConfig fills in the level's default
        raise ValueError("the training config names no reward")
    spec = parse_reward(config.reward, config.level, config.reward_weights, config.obstacle_scale)
    penalty = config.collision_penalty
    if penalty is None:
        d = EpisodeConfig()
        penalty = d.collision_penalty_low if config.level == "low" else d.collision_penalty_high
    steps = int(model.num_timesteps)
    manifest: dict[str, Any] = {
        "name": config.name, "level": config.level, "algo": "td3", "weights": model_path.name, "sha256": sha,
        "description": f"TD3 ({config.level} level) trained on {config.scenario} with reward {spec.name}, "
                       f"partner {config.partner}",
        "observation_fingerprint": observation_fingerprint(config.level, EpisodeConfig(**config.env_kwargs),
                                                          config.high_action),
        "commit": monitor.commit, "trained": utc_now(), "sessions": monitor.sessions,
        "scenario": config.scenario, "reward": {**spec.as_dict(), "collision_penalty": penalty},
        "partner": config.partner, "steps": steps, "episodes": monitor.n_episodes, "seed": config.seed,
        "wall_time_s": round(wall, 1), "n_envs": config.n_envs,
        "hyperparameters": config.hyperparameters(),
        "policy": {"class": POLICY_CLASS, "parameters": int(sum(p.numel() for p in model.policy.parameters()))},
        "eval": {"seed": config.eval_seed, **{k: v for k, v in final.items() if k != "wall_time_s"}},
        "throughput": throughput(config, monitor.timing, steps, wall),
        "files": {"learning_curve": curve.name, "episodes": "progress.csv", "evaluations": "eval.csv",
                  "tensorboard": "tensorboard/"},
        "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
                     "python": sys.version.split()[0]},
        "environment": environment_fingerprint(),
        "config": config.as_dict(),
        # the steps reached, without the time limit: the command of the run that was made
        "command": config.command(steps),
    }
    if monitor.best_model is not None:
        # the run's best held-out evaluation and its model (best_model.zip), beside the final one
        manifest["best_eval"] = {**monitor.best_model, "weights": BEST_MODEL}
    if monitor.stopped_by:
        manifest["stopped_by"] = monitor.stopped_by
    if monitor.commit != git_commit():
        manifest["finished_with_commit"] = git_commit()
    return atomic_write_text(out / "manifest.json", json.dumps(strict_json(manifest), indent=1) + "\n")
