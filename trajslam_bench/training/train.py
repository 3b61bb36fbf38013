"""Train a TD3 agent of either level on Stable-Baselines3: ``trajslam-bench train {low,high} SCENARIO``.

One run writes into its output folder:

* ``model.zip`` (the trained model), ``manifest.json`` (what the registry needs to load it
  as an agent, plus how it was trained: scenario, reward, partner, steps, seed, wall time,
  commit, hyper-parameters, throughput, the held-out evaluation and the command line);
* ``progress.csv`` (one row per training episode), ``eval.csv`` (one row per held-out
  evaluation) and ``learning_curve.png`` (moving average over 20 episodes);
* ``tensorboard/`` (SB3's losses plus the episode and evaluation metrics);
* ``checkpoints/`` (model and replay buffer every ``checkpoint_every`` steps;
  ``latest.json`` names the last complete one). ``resume=True`` continues from it: the
  step count, the replay buffer, the logs (cut back to the checkpoint) and the episode
  sequence (the episode a killed worker was playing is skipped).

The environments run in ``n_envs`` processes (``SubprocVecEnv``) and play the episodes of
the protocol seed ``seed`` (:mod:`trajslam_bench.training.envs`). A NaN or infinity in an
observation, a reward, an action (:class:`~trajslam_bench.training.checks.FiniteCheck`, SB3's
``VecCheckNan``) or a loss stops the run with :class:`TrainingError`, leaving the last
checkpoint in place. The model is an
:class:`~trajslam_bench.training.prior_td3.ActionPriorTD3`, the bookkeeping a
:class:`~trajslam_bench.training.callbacks.TrainingMonitor`, and
:mod:`~trajslam_bench.training.manifest` writes the manifest.
"""

from __future__ import annotations

import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trajslam_bench.training.checkpoints import CHECKPOINTS, LATEST, TrainingError, latest_checkpoint, utc_now
from trajslam_bench.training.config import TrainConfig
from trajslam_bench.training.curves import plot_learning_curve
from trajslam_bench.training.evaluation import evaluate_policy

__all__ = ["train", "train_from_args", "config_from_args", "TrainingError", "TrainResult", "evaluate_policy",
           "latest_checkpoint", "CHECKPOINTS", "LATEST"]


@dataclass
class TrainResult:
    """Where a finished run put its files, and what it measured."""

    out: Path
    model: Path
    manifest: Path
    steps: int
    episodes: int
    wall_time_s: float
    eval: dict


def _make_model(config: TrainConfig, venv: Any, out: Path) -> Any:
    from stable_baselines3.common.noise import NormalActionNoise

    from trajslam_bench.agents.td3_policy import SharedEncoderTD3Policy, default_policy_kwargs
    from trajslam_bench.training.prior_td3 import ActionPriorTD3
    from trajslam_bench.training.replay import PooledMapsReplayBuffer

    d = venv.action_space.shape[0]
    grid = getattr(venv.observation_space, "spaces", {}).get("grid")
    pooled = config.critic_encoder and config.grid_pool == 2 and grid is not None
    # the suite's own gradient step reads pooled views (ActionPriorTD3.features); SB3's would not
    buffer: dict[str, Any] = {"replay_buffer_class": PooledMapsReplayBuffer} if pooled else {}
    return ActionPriorTD3(
        SharedEncoderTD3Policy, venv, action_prior=config.action_prior, prior_action=config.prior_action,
        action_prior_steps=config.action_prior_steps, overlap=config.overlap,
        learning_rate=config.learning_rate,
        buffer_size=int(config.buffer_size or config.steps), learning_starts=config.learning_starts,
        batch_size=config.batch_size, tau=config.tau, gamma=config.gamma, train_freq=(config.train_freq, "step"),
        gradient_steps=config.gradient_steps_per_phase,
        action_noise=NormalActionNoise(np.zeros(d), config.action_noise * np.ones(d)),
        policy_delay=config.policy_delay, target_policy_noise=config.policy_noise,
        target_noise_clip=config.noise_clip,
        policy_kwargs=default_policy_kwargs(config.level, config.features_dim, config.net_arch, config.critic_encoder,
                                            config.grid_pool),
        tensorboard_log=str(out / "tensorboard"), seed=config.seed, device="cpu", verbose=0, **buffer)


def _check_resume(config: TrainConfig, out: Path, resume: bool) -> dict | None:
    """The checkpoint state to continue from (``None``: a new run), or why the run cannot start."""
    state = latest_checkpoint(out) if resume else None
    if resume and state is None:
        raise TrainingError(f"--resume: no checkpoint in {out / CHECKPOINTS} (nothing to resume)")
    if state is not None:
        saved = TrainConfig.from_dict(state["config"])
        diff = saved.differences(config)
        if diff:
            lines = ", ".join(f"{k}: checkpoint {a!r}, now {b!r}" for k, (a, b) in diff.items())
            raise TrainingError(f"--resume: the settings differ from the checkpoint's in {out} ({lines}); "
                                f"repeat the original command with --resume")
        if config.steps < state["num_timesteps"]:
            raise TrainingError(f"--resume: the checkpoint already has {state['num_timesteps']} steps, more than "
                                f"--steps {config.steps}")
    elif latest_checkpoint(out) is not None or (out / "manifest.json").exists():
        raise TrainingError(f"{out} already holds a training run; pass --resume to continue it, or choose "
                            f"another --out")
    return state


def train(config: TrainConfig, resume: bool = False, progress: bool = True) -> TrainResult:
    """Train (or, with ``resume``, continue training) the agent ``config`` describes.

    Raises:
        TrainingError: nothing to resume, a resume whose settings differ from the
            checkpoint's, an output folder that already holds another run, or a NaN/inf
            in an observation, reward, action or loss.
    """
    import torch as th

    from trajslam_bench.io import git_commit
    from trajslam_bench.training.allocator import keep_freed_memory
    from trajslam_bench.training.callbacks import TrainingMonitor
    from trajslam_bench.training.checks import FiniteCheck
    from trajslam_bench.training.envs import level_env, make_vec_env
    from trajslam_bench.training.manifest import write_manifest
    from trajslam_bench.training.prior_td3 import ActionPriorTD3

    out = Path(config.out)
    state = _check_resume(config, out, resume)
    out.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(int(config.torch_threads))
    keep_freed_memory()

    options = config.env_options()
    venv: Any = FiniteCheck(make_vec_env(config.level, options, config.seed, config.n_envs,
                                    first_episode=state["next_episode"] if state else None,
                                    subprocess=True if config.overlap else None), out / CHECKPOINTS)
    overlapped = None
    if config.overlap:
        from trajslam_bench.training.overlap import OverlappedVecEnv

        venv = overlapped = OverlappedVecEnv(venv)
    eval_env = level_env(config.level, options)
    monitor = TrainingMonitor(config, out, state, eval_env, progress)
    commit = git_commit()
    if state is None:
        monitor.commit = commit
    monitor.sessions.append({"from_step": int(state["num_timesteps"]) if state else 0, "commit": commit,
                             "started": utc_now()})
    previous = _terminate_as_interrupt()
    try:
        if state is not None:
            folder = Path(state["_folder"])
            # the action prior is part of the saved model: load() restores it
            model = ActionPriorTD3.load(folder / "model.zip", env=venv, device="cpu")
            model.load_replay_buffer(folder / "replay_buffer.pkl")
            model.overlap = config.overlap  # a checkpoint older than the setting has none
        else:
            model = _make_model(config, venv, out)
        if overlapped is not None:
            overlapped.hook = model.run_pending
        remaining = config.steps - model.num_timesteps
        if remaining > 0:
            try:
                model.learn(total_timesteps=remaining, callback=monitor, reset_num_timesteps=state is None,
                            tb_log_name="td3", log_interval=10)
            except KeyboardInterrupt:
                monitor.close()
                folder = monitor.checkpoint(model)
                print(f"\ninterrupted at step {model.num_timesteps}; checkpoint written to {folder}; continue with "
                      f"the same command and --resume", file=sys.stderr)
                raise
        monitor.close()
        # with --overlap an evaluation at the last step saw the model before its last gradient steps: evaluate again
        evaluated = monitor.last_eval == model.num_timesteps and monitor.n_evals > 0 and not model.held_back_at_end
        final = _last_eval_row(out) if evaluated else monitor.evaluate(model)
        model_path = out / "model.zip"
        model.save(model_path)
        monitor.checkpoint(model)
        wall = monitor.wall()
    finally:
        signal.signal(signal.SIGTERM, previous)
        try:
            venv.close()
        except (EOFError, BrokenPipeError, ConnectionResetError):  # workers already gone (Ctrl-C reached them)
            pass
    curve = plot_learning_curve(out / "progress.csv", out / "eval.csv", out / "learning_curve.png", config.level,
                                title=f"TD3 {config.level} level on {config.scenario} (reward {config.reward}, "
                                      f"partner {config.partner})")
    manifest = write_manifest(config, out, model_path, model, monitor, final, wall, curve)
    return TrainResult(out, model_path, manifest, int(model.num_timesteps), monitor.n_episodes, wall, final)


def _terminate_as_interrupt() -> Any:
    """Treat SIGTERM (a scheduler's stop, ``kill``) like Ctrl-C: checkpoint, then stop. Returns the old handler."""
    def handler(signum, frame):
        raise KeyboardInterrupt
    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        return signal.getsignal(signal.SIGTERM)


def _last_eval_row(out: Path) -> dict:
    from trajslam_bench.training.curves import read_csv

    cols = read_csv(out / "eval.csv")
    return {k: float(v[-1]) for k, v in cols.items()}


def config_from_args(args: Any) -> TrainConfig:
    """The :class:`TrainConfig` of parsed ``trajslam-bench train`` arguments."""
    from trajslam_bench.training.options import from_namespace

    config: TrainConfig = from_namespace(args, TrainConfig)
    return config


def train_from_args(args: Any) -> TrainResult:
    """Run ``trajslam-bench train`` from its parsed arguments."""
    return train(config_from_args(args), resume=args.resume, progress=not args.quiet)
