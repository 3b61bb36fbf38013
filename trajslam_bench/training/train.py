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
observation, a reward, an action or a loss stops the run with :class:`TrainingError`,
leaving the last checkpoint in place.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trajslam_bench.bench.outputs import atomic_write_text
from trajslam_bench.bench.records import git_commit, strict_json
from trajslam_bench.fingerprint import environment_fingerprint
from trajslam_bench.training.config import TrainConfig
from trajslam_bench.training.curves import EPISODE_FIELDS, EVAL_FIELDS, CsvLog, plot_learning_curve
from trajslam_bench.training.envs import held_out_seeds, make_vec_env

__all__ = ["train", "train_from_args", "config_from_args", "TrainingError", "TrainResult", "evaluate_policy",
           "latest_checkpoint"]

CHECKPOINTS = "checkpoints"
LATEST = "latest.json"


class TrainingError(RuntimeError):
    """A training run that cannot start or continue (bad resume, NaN, nothing to resume)."""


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


# ---------------------------------------------------------------------------- NaN guard
def _nan_guard(venv, where: Path):
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class NaNGuard(VecEnvWrapper):
        """Stop on a NaN or infinity in an action, an observation or a reward, naming it."""

        def __init__(self, venv) -> None:
            super().__init__(venv)
            self.steps = 0

        def _check(self, what: str, value, event: str) -> None:
            if isinstance(value, dict):
                for k, v in value.items():
                    self._check(f"{what} {k!r}", v, event)
                return
            arr = np.asarray(value)
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                bad = sorted({int(i) for i in np.argwhere(~np.isfinite(arr.reshape(len(arr), -1)))[:, 0]})
                raise TrainingError(f"non-finite value (NaN or inf) in the {what} of worker(s) {bad} {event} after "
                                    f"{self.steps} vector steps of this session; training stopped, the last "
                                    f"checkpoint in {where} is kept")

        def step_async(self, actions) -> None:
            self._check("action", actions, "(from the policy)")
            self.venv.step_async(actions)

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            self.steps += 1
            self._check("observation", obs, "(from the environment)")
            self._check("reward", rewards, "(from the environment)")
            return obs, rewards, dones, infos

        def reset(self):
            obs = self.venv.reset()
            self._check("observation", obs, "(at reset)")
            return obs

    return NaNGuard(venv)


# ---------------------------------------------------------------------------- evaluation
def _episode_metrics(infos: list[dict], total: float, steps: int) -> dict[str, float]:
    def mean(key: str) -> float:
        vals = [float(i[key]) for i in infos if key in i and i[key] is not None and np.isfinite(float(i[key]))]
        return float(np.mean(vals)) if vals else float("nan")

    last = infos[-1] if infos else {}
    return {"return": float(total), "length": int(steps), "collided": bool(any(i.get("collided") for i in infos)),
            "coverage": float(last.get("coverage", float("nan"))), "rmse_position": mean("rmse_position"),
            "rmse_orientation": mean("rmse_orientation"), "rmse_landmarks": mean("rmse_landmarks")}


def evaluate_policy(model, env, seeds: list[int]) -> dict[str, float]:
    """Play one deterministic episode per world seed; the means of the episodes' metrics.

    An episode's RMSEs are means over its trajectories (each already a mean over its ticks,
    eq. 4.21), as the benchmark scores them; ``coverage`` is the share of landmarks found.
    """
    rows = []
    for s in seeds:
        obs, _ = env.reset(seed=int(s))
        infos, total, steps, done = [], 0.0, 0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, info = env.step(action)
            infos.append(info)
            total += float(r)
            steps += 1
            done = term or trunc
        rows.append(_episode_metrics(infos, total, steps))
    out = {k: float(np.nanmean([r[k] for r in rows])) if any(np.isfinite(r[k]) for r in rows) else float("nan")
           for k in ("return", "coverage", "rmse_position", "rmse_orientation", "rmse_landmarks")}
    out["collided"] = float(np.mean([r["collided"] for r in rows]))
    out["episodes"] = len(rows)
    return out


# ---------------------------------------------------------------------------- checkpoints
def latest_checkpoint(out: str | Path) -> dict | None:
    """The state of the last complete checkpoint under ``out`` (``None`` when there is none)."""
    path = Path(out) / CHECKPOINTS / LATEST
    if not path.exists():
        return None
    try:
        state = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise TrainingError(f"{path}: unreadable checkpoint index: {exc}") from exc
    folder = path.parent / state.get("dir", "")
    # resuming unpickles the model and replay buffer: only ever this run's own files
    if path.parent.resolve() not in folder.resolve().parents:
        raise TrainingError(f"{path} names the checkpoint {folder}, outside this run's {path.parent}")
    for f in ("model.zip", "replay_buffer.pkl"):
        if not (folder / f).is_file():
            raise TrainingError(f"{path} names the checkpoint {folder}, but its {f} is missing")
    state["_folder"] = str(folder)
    return state


def _callback_class():
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainingMonitor(BaseCallback):
        """Episode log, progress bar, held-out evaluation, checkpoints, loss guard, throughput."""

        def __init__(self, run: _Run) -> None:
            super().__init__()
            self.run = run

        def _on_training_start(self) -> None:
            self.run.on_start(self.model)

        def _on_rollout_start(self) -> None:
            self.run.after_train(self.model)

        def _on_rollout_end(self) -> None:
            self.run.rollout_end()

        def _on_step(self) -> bool:
            return self.run.on_step(self.model, self.locals)

        def _on_training_end(self) -> None:
            self.run.after_train(self.model)

    return TrainingMonitor


class _Run:
    """The bookkeeping of one training session (the SB3 callback delegates here)."""

    def __init__(self, config: TrainConfig, out: Path, state: dict | None, eval_env, progress: bool) -> None:
        self.config = config
        self.out = out
        self.eval_env = eval_env
        self.progress = progress
        n = config.n_envs
        self.episodes = CsvLog(out / "progress.csv", EPISODE_FIELDS)
        self.evals = CsvLog(out / "eval.csv", EVAL_FIELDS)
        st = state or {}
        self.episodes.start(st.get("episode_rows"))
        self.evals.start(st.get("eval_rows"))
        self.n_episodes = int(st.get("episode_rows", 0))
        self.n_evals = int(st.get("eval_rows", 0))
        # the episode each worker plays now; a resumed worker skips the one it was playing
        self.current = list(st.get("next_episode", range(n)))
        self.wall_before = float(st.get("wall_time_s", 0.0))
        self.timing = dict(st.get("timing", {"rollout_s": 0.0, "train_s": 0.0}))
        self.last_checkpoint = int(st.get("num_timesteps", 0))
        self.last_eval = int(st.get("last_eval_step", 0))
        self.best = st.get("best_eval")
        self.returns: list[float] = []
        self.acc = [self._fresh() for _ in range(n)]
        self.t0 = time.perf_counter()
        self.t_mark = self.t0
        self.bar = None

    @staticmethod
    def _fresh() -> dict:
        return {"reward": 0.0, "steps": 0, "infos": []}

    def wall(self) -> float:
        return self.wall_before + time.perf_counter() - self.t0

    # -- SB3 hooks
    def on_start(self, model) -> None:
        if self.progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.config.steps, initial=model.num_timesteps, unit="step",
                            desc=f"train {self.config.level} {self.config.scenario}", dynamic_ncols=True,
                            file=sys.stderr)
        self.t_mark = time.perf_counter()

    def rollout_end(self) -> None:
        now = time.perf_counter()
        self.timing["rollout_s"] += now - self.t_mark
        self.t_mark = now

    def after_train(self, model) -> None:
        """Between the end of a rollout and the start of the next one SB3 ran its gradient steps."""
        now = time.perf_counter()
        self.timing["train_s"] += now - self.t_mark
        self.t_mark = now
        values = getattr(model.logger, "name_to_value", {})
        for key in ("train/critic_loss", "train/actor_loss"):
            v = values.get(key)
            if v is not None and not np.isfinite(v):
                raise TrainingError(f"the {key.split('/')[1].replace('_', ' ')} became {v} at step "
                                    f"{model.num_timesteps}; training stopped (try a lower --lr or a smaller reward "
                                    f"scale), the last checkpoint in {self.out / CHECKPOINTS} is kept")

    def on_step(self, model, local: dict) -> bool:
        """Log finished episodes, evaluate and checkpoint when due; ``False`` once the time limit is spent."""
        cfg = self.config
        rewards, dones, infos = local["rewards"], local["dones"], local["infos"]
        for i in range(len(dones)):
            a = self.acc[i]
            a["reward"] += float(rewards[i])
            a["steps"] += 1
            a["infos"].append({k: v for k, v in infos[i].items() if k in ("collided", "coverage", "rmse_position",
                                                                            "rmse_orientation", "rmse_landmarks")})
            if dones[i]:
                m = _episode_metrics(a["infos"], a["reward"], a["steps"])
                self.n_episodes += 1
                self.episodes.append({"episode": self.n_episodes, "step": model.num_timesteps, "worker": i,
                                      "episode_index": self.current[i], "wall_time_s": round(self.wall(), 2), **m})
                self.returns.append(m["return"])
                model.logger.record("episode/return", m["return"])
                model.logger.record("episode/return_ma20", float(np.mean(self.returns[-20:])))
                metric = "rmse_landmarks" if cfg.level == "low" else "coverage"
                if np.isfinite(m[metric]):
                    model.logger.record(f"episode/{metric}", m[metric])
                model.logger.record("episode/collided", float(m["collided"]))
                self.current[i] += cfg.n_envs
                self.acc[i] = self._fresh()
        if self.bar is not None:
            self.bar.update(model.num_timesteps - self.bar.n)
            post = {"ep": self.n_episodes}
            if self.returns:
                post["ret20"] = f"{np.mean(self.returns[-20:]):.3g}"
            if self.best is not None:
                post["eval"] = f"{self.best:.3g}"
            self.bar.set_postfix(post, refresh=False)
        if model.num_timesteps - self.last_eval >= cfg.eval_every:
            self.evaluate(model)
        if model.num_timesteps - self.last_checkpoint >= cfg.checkpoint_every:
            self.checkpoint(model)
        if cfg.max_minutes is not None and self.wall() >= 60.0 * cfg.max_minutes:
            self.stopped_by = f"time limit ({cfg.max_minutes:g} min)"
            return False
        return True

    stopped_by: str | None = None

    # -- evaluation and checkpoints
    def evaluate(self, model) -> dict:
        t = time.perf_counter()
        seeds = held_out_seeds(self.config.eval_seed, self.config.eval_episodes, exclude=(self.config.seed,))
        result = evaluate_policy(model, self.eval_env, seeds)
        self.t_mark += time.perf_counter() - t  # evaluation time is neither rollout nor training
        self.last_eval = model.num_timesteps
        self.n_evals += 1
        self.evals.append({"step": model.num_timesteps, "wall_time_s": round(self.wall(), 2), **result})
        for k in ("return", "coverage", "rmse_landmarks", "rmse_position", "collided"):
            if np.isfinite(result[k]):
                model.logger.record(f"eval/{k}", result[k])
        self.best = result["rmse_landmarks"] if self.config.level == "low" else result["coverage"]
        return result

    def state(self, model, folder: str) -> dict:
        n = self.config.n_envs
        return {"dir": folder, "num_timesteps": int(model.num_timesteps), "episode_rows": self.n_episodes,
                "eval_rows": self.n_evals, "next_episode": [c + n for c in self.current],
                "wall_time_s": round(self.wall(), 3), "timing": self.timing, "last_eval_step": self.last_eval,
                "best_eval": self.best, "config": self.config.as_dict(), "commit": self.commit,
                "saved": _now()}

    commit: str | None = None

    def checkpoint(self, model) -> Path:
        t = time.perf_counter()
        root = self.out / CHECKPOINTS
        name = f"step-{model.num_timesteps:09d}"
        folder = root / name
        tmp = root / (name + ".part")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        model.save(tmp / "model.zip")
        model.save_replay_buffer(tmp / "replay_buffer.pkl")
        shutil.rmtree(folder, ignore_errors=True)
        tmp.rename(folder)
        self.last_checkpoint = model.num_timesteps
        self.t_mark += time.perf_counter() - t
        atomic_write_text(root / LATEST, json.dumps(strict_json(self.state(model, name)), indent=1))
        for old in root.glob("step-*"):
            if old.name != name:
                shutil.rmtree(old, ignore_errors=True)
        return folder

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


# ---------------------------------------------------------------------------- the run
def add_action_prior(model, weight: float, prior=None) -> None:
    """Make TD3's actor maximise ``Q(s, a) - weight * mean|Q| * mean((a - prior)^2)``.

    See ``TrainConfig.action_prior``.

    SB3's TD3 uses ``critic.q1_forward`` for the actor's loss only, so wrapping it there
    changes the actor's objective and nothing else; the saved model is plain TD3. Installed
    again after every load (a resumed run).
    """
    import torch as th

    if weight <= 0:
        return
    critic = model.critic
    plain = type(critic).q1_forward.__get__(critic)
    target = th.as_tensor(np.zeros(model.action_space.shape) if prior is None else np.asarray(prior, np.float32),
                          dtype=th.float32)

    def q1_with_prior(obs, actions):
        q = plain(obs, actions)
        scale = q.abs().mean().detach()
        return q - weight * scale * ((actions - target.to(actions.device)) ** 2).mean(dim=1, keepdim=True)

    critic.q1_forward = q1_with_prior


def _make_model(config: TrainConfig, venv, out: Path):
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    from trajslam_bench.agents.td3_policy import SharedEncoderTD3Policy, default_policy_kwargs

    d = venv.action_space.shape[0]
    return TD3(
        SharedEncoderTD3Policy, venv, learning_rate=config.learning_rate,
        buffer_size=int(config.buffer_size or config.steps), learning_starts=config.learning_starts,
        batch_size=config.batch_size, tau=config.tau, gamma=config.gamma, train_freq=(config.train_freq, "step"),
        gradient_steps=config.gradient_steps,
        action_noise=NormalActionNoise(np.zeros(d), config.action_noise * np.ones(d)),
        policy_delay=config.policy_delay, target_policy_noise=config.policy_noise,
        target_noise_clip=config.noise_clip,
        policy_kwargs=default_policy_kwargs(config.level, config.features_dim, config.net_arch, config.critic_encoder),
        tensorboard_log=str(out / "tensorboard"), seed=config.seed, device="cpu", verbose=0)


def train(config: TrainConfig, resume: bool = False, progress: bool = True) -> TrainResult:
    """Train (or, with ``resume``, continue training) the agent ``config`` describes.

    Raises:
        TrainingError: nothing to resume, a resume whose settings differ from the
            checkpoint's, an output folder that already holds another run, or a NaN/inf
            in an observation, reward, action or loss.
    """
    import torch as th
    from stable_baselines3 import TD3

    from trajslam_bench.envs import HighLevelEnv, LowLevelEnv

    out = Path(config.out)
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
    out.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(int(config.torch_threads))

    options = config.env_options()
    venv = _nan_guard(make_vec_env(config.level, options, config.seed, config.n_envs,
                                   first_episode=state["next_episode"] if state else None), out / CHECKPOINTS)
    eval_env = (LowLevelEnv if config.level == "low" else HighLevelEnv)(**options)
    run = _Run(config, out, state, eval_env, progress)
    run.commit = state.get("commit") if state else git_commit()
    previous = _terminate_as_interrupt()
    try:
        if state is not None:
            folder = Path(state["_folder"])
            model = TD3.load(folder / "model.zip", env=venv, device="cpu")
            model.load_replay_buffer(folder / "replay_buffer.pkl")
        else:
            model = _make_model(config, venv, out)
        add_action_prior(model, config.action_prior, config.prior_action)
        remaining = config.steps - model.num_timesteps
        if remaining > 0:
            try:
                model.learn(total_timesteps=remaining, callback=_callback_class()(run),
                            reset_num_timesteps=state is None, tb_log_name="td3", log_interval=10)
            except KeyboardInterrupt:
                run.close()
                folder = run.checkpoint(model)
                print(f"\ninterrupted at step {model.num_timesteps}; checkpoint written to {folder}; continue with "
                      f"the same command and --resume", file=sys.stderr)
                raise
        run.close()
        final = run.evaluate(model) if run.last_eval != model.num_timesteps or run.n_evals == 0 else \
            _last_eval_row(out)
        model_path = out / "model.zip"
        model.save(model_path)
        run.checkpoint(model)
        wall = run.wall()
    finally:
        signal.signal(signal.SIGTERM, previous)
        try:
            venv.close()
        except (EOFError, BrokenPipeError, ConnectionResetError):  # workers already gone (Ctrl-C reached them)
            pass
    curve = plot_learning_curve(out / "progress.csv", out / "eval.csv", out / "learning_curve.png", config.level,
                                title=f"TD3 {config.level} level on {config.scenario} (reward {config.reward}, "
                                      f"partner {config.partner})")
    manifest = _write_manifest(config, out, model_path, model, run, final, wall, curve)
    return TrainResult(out, model_path, manifest, int(model.num_timesteps), run.n_episodes, wall, final)


def _terminate_as_interrupt():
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


def _throughput(run: _Run, steps: int, wall: float) -> dict:
    t = run.timing
    rollout_s, train_s = float(t.get("rollout_s", 0.0)), float(t.get("train_s", 0.0))
    out = {"steps_per_s_overall": steps / wall if wall > 0 else None,
           "steps_per_s_env_only": steps / rollout_s if rollout_s > 0 else None,
           "share_of_time_in_gradient_updates": train_s / (train_s + rollout_s) if train_s + rollout_s > 0 else None,
           "rollout_s": rollout_s, "train_s": train_s}
    grad_steps = max(steps - run.config.learning_starts, 0) // (run.config.n_envs * run.config.train_freq) \
        * run.config.gradient_steps
    out["gradient_steps"] = int(grad_steps)
    out["ms_per_gradient_step"] = 1000.0 * train_s / grad_steps if grad_steps else None
    return out


def _write_manifest(config: TrainConfig, out: Path, model_path: Path, model, run: _Run, final: dict, wall: float,
                    curve: Path) -> Path:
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
        "observation_fingerprint": observation_fingerprint(config.level, EpisodeConfig(**config.env_kwargs)),
        "commit": run.commit, "trained": _now(),
        "scenario": config.scenario, "reward": {**spec.as_dict(), "collision_penalty": penalty},
        "partner": config.partner, "steps": steps, "episodes": run.n_episodes, "seed": config.seed,
        "wall_time_s": round(wall, 1), "n_envs": config.n_envs,
        "hyperparameters": config.hyperparameters(),
        "policy": {"class": "trajslam_bench.agents.td3_policy:SharedEncoderTD3Policy",
                   "parameters": int(sum(p.numel() for p in model.policy.parameters()))},
        "eval": {"seed": config.eval_seed, **{k: v for k, v in final.items() if k != "wall_time_s"}},
        "throughput": _throughput(run, steps, wall),
        "files": {"learning_curve": curve.name, "episodes": "progress.csv", "evaluations": "eval.csv",
                  "tensorboard": "tensorboard/"},
        "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
                     "python": sys.version.split()[0]},
        "environment": environment_fingerprint(),
        "config": config.as_dict(),
        "command": config.command(steps if steps != config.steps else None),
    }
    if run.stopped_by:
        manifest["stopped_by"] = run.stopped_by
    if run.commit != git_commit():
        manifest["finished_with_commit"] = git_commit()
    return atomic_write_text(out / "manifest.json", json.dumps(strict_json(manifest), indent=1) + "\n")


def _pairs(items: list[str], what: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{what} takes KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def config_from_args(args) -> TrainConfig:
    """The :class:`TrainConfig` of parsed ``trajslam-bench train`` arguments."""
    weights = _pairs(args.reward_weight, "--reward-weight")
    for k, v in weights.items():
        if not isinstance(v, (int, float)):
            raise ValueError(f"--reward-weight {k}: the weight must be a number, got {v!r}")
    config = TrainConfig(
        level=args.level, scenario=args.scenario, steps=args.steps, out=args.out, seed=args.seed, name=args.name,
        partner=args.partner, reward=args.reward, reward_weights=weights, collision_penalty=args.collision_penalty,
        obstacle_scale=args.obstacle_scale, n_envs=args.n_envs, batch_size=args.batch_size, gamma=args.gamma,
        tau=args.tau, learning_rate=args.lr, learning_starts_episodes=args.learning_starts_episodes,
        policy_noise=args.policy_noise, noise_clip=args.noise_clip, policy_delay=args.policy_delay,
        action_noise=args.action_noise, action_prior=args.action_prior,
        prior_action=tuple(args.prior_action) if args.prior_action is not None else None,
        train_freq=args.train_freq, gradient_steps=args.gradient_steps,
        buffer_size=args.buffer_size, features_dim=args.features_dim, net_arch=tuple(args.net_arch),
        critic_encoder=not args.separate_extractors, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
        eval_seed=args.eval_seed, checkpoint_every=args.checkpoint_every, torch_threads=args.threads,
        max_minutes=args.max_minutes, env_kwargs=_pairs(args.env_option, "--env-option"))
    return config


def train_from_args(args) -> TrainResult:
    """Run ``trajslam-bench train`` from its parsed arguments."""
    return train(config_from_args(args), resume=args.resume, progress=not args.quiet)
