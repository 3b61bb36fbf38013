"""The Stable-Baselines3 callback of a training run: :class:`TrainingMonitor`.

It keeps the episode log (``progress.csv``), runs the held-out evaluations (``eval.csv``),
keeps the model of the best evaluation so far (``best_model.zip``, as SB3's ``EvalCallback``
keeps its ``best_model``), writes the checkpoints, shows the progress bar, stops on a
non-finite loss or at the time limit, and measures where the time goes (rollouts against
gradient steps).
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from trajslam_bench.training.checkpoints import CHECKPOINTS, TrainingError, utc_now, write_checkpoint
from trajslam_bench.training.config import TrainConfig
from trajslam_bench.training.curves import EPISODE_FIELDS, EVAL_FIELDS, CsvLog
from trajslam_bench.training.envs import held_out_seeds
from trajslam_bench.training.evaluation import (HIGHER_IS_BETTER, INFO_KEYS, LEVEL_METRIC, episode_metrics,
                                                 evaluate_policy)

__all__ = ["TrainingMonitor", "BEST_MODEL"]

BEST_MODEL = "best_model.zip"
"""The model of the run's best held-out evaluation so far, beside ``model.zip``."""
KEPT_MODELS = "models"
"""The folder of ``--keep-models``: every checkpoint's ``model.zip``, as ``step-N.zip``."""


class TrainingMonitor(BaseCallback):
    """Episode log, progress bar, held-out evaluation, checkpoints, loss guard, throughput.

    Args:
        config: the run.
        out: its output folder.
        state: the checkpoint state a resumed run continues from (``None``: a new run).
        eval_env: the environment of the held-out evaluations.
        progress: show a progress bar.
    """

    def __init__(self, config: TrainConfig, out: Path, state: dict | None, eval_env: Any, progress: bool) -> None:
        super().__init__()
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
        # the last evaluation's score, for the progress bar (older checkpoints call it best_eval)
        self.last_score = st.get("last_eval_score", st.get("best_eval"))
        self.best_model: dict | None = st.get("best_model")  # step and score of best_model.zip
        self.metric = LEVEL_METRIC[config.level]
        self.commit: str | None = st.get("commit")
        # one entry per train() call of the run: where it started, from which code (older checkpoints: the first)
        self.sessions: list[dict] = list(st.get("sessions") or (
            [{"from_step": 0, "commit": self.commit, "started": None}] if st else []))
        self.stopped_by: str | None = None
        self.returns: list[float] = []
        self.acc = [self._fresh() for _ in range(n)]
        self.t0 = time.perf_counter()
        self.t_mark = self.t0
        self.bar: Any = None

    @staticmethod
    def _fresh() -> dict:
        return {"reward": 0.0, "steps": 0, "infos": []}

    def wall(self) -> float:
        """Training wall time so far, over every session of the run."""
        return self.wall_before + time.perf_counter() - self.t0

    # -- SB3 hooks
    def _on_training_start(self) -> None:
        if self.progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.config.steps, initial=self.model.num_timesteps, unit="step",
                            desc=f"train {self.config.level} {self.config.scenario}", dynamic_ncols=True,
                            file=sys.stderr)
        self.t_mark = time.perf_counter()

    def _on_rollout_start(self) -> None:
        self._after_train()

    def _on_rollout_end(self) -> None:
        now = time.perf_counter()
        # with --overlap the gradient steps ran inside the rollout's vector steps: they count as training
        overlapped = float(getattr(self.model, "overlapped_train_s", 0.0))
        if overlapped:
            setattr(self.model, "overlapped_train_s", 0.0)  # noqa: B010 (an ActionPriorTD3 attribute)
        self.timing["rollout_s"] += now - self.t_mark - overlapped
        self.timing["train_s"] += overlapped
        self.t_mark = now

    def _on_training_end(self) -> None:
        self._after_train()

    def _after_train(self) -> None:
        # between the end of a rollout and the start of the next one SB3 ran its gradient steps
        model = self.model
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

    def _on_step(self) -> bool:
        """Log finished episodes, evaluate and checkpoint when due; ``False`` once the time limit is spent."""
        cfg, model = self.config, self.model
        rewards, dones, infos = self.locals["rewards"], self.locals["dones"], self.locals["infos"]
        for i in range(len(dones)):
            a = self.acc[i]
            a["reward"] += float(rewards[i])
            a["steps"] += 1
            a["infos"].append({k: v for k, v in infos[i].items() if k in INFO_KEYS})
            if dones[i]:
                m = episode_metrics(a["infos"], a["reward"], a["steps"])
                self.n_episodes += 1
                self.episodes.append({"episode": self.n_episodes, "step": model.num_timesteps, "worker": i,
                                      "episode_index": self.current[i], "wall_time_s": round(self.wall(), 2), **m})
                self.returns.append(m["return"])
                model.logger.record("episode/return", m["return"])
                model.logger.record("episode/return_ma20", float(np.mean(self.returns[-20:])))
                if np.isfinite(m[self.metric]):
                    model.logger.record(f"episode/{self.metric}", m[self.metric])
                model.logger.record("episode/collided", float(m["collided"]))
                self.current[i] += cfg.n_envs
                self.acc[i] = self._fresh()
        if self.bar is not None:
            self.bar.update(model.num_timesteps - self.bar.n)
            post: dict[str, Any] = {"ep": self.n_episodes}
            if self.returns:
                post["ret20"] = f"{np.mean(self.returns[-20:]):.3g}"
            if self.last_score is not None:
                post["eval"] = f"{self.last_score:.3g}"
            self.bar.set_postfix(post, refresh=False)
        if model.num_timesteps - self.last_eval >= cfg.eval_every:
            self.evaluate(model)
        if model.num_timesteps - self.last_checkpoint >= cfg.checkpoint_every:
            self.checkpoint(model)
        if cfg.max_minutes is not None and self.wall() >= 60.0 * cfg.max_minutes:
            self.stopped_by = f"time limit ({cfg.max_minutes:g} min)"
            return False
        return True

    # -- evaluation and checkpoints
    def evaluate(self, model: Any) -> dict:
        """Evaluate ``model`` on the held-out episodes now, logging the result."""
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
        self.last_score = result[self.metric]
        self._keep_if_best(model, self.last_score)
        return result

    def _keep_if_best(self, model: Any, score: float) -> None:
        if not np.isfinite(score):
            return
        sign = 1.0 if self.metric in HIGHER_IS_BETTER else -1.0
        if self.best_model is None or sign * score > sign * float(self.best_model["score"]):
            t = time.perf_counter()
            model.save(self.out / BEST_MODEL)
            self.t_mark += time.perf_counter() - t
            self.best_model = {"step": int(model.num_timesteps), "score": float(score), "metric": self.metric}

    def state(self, model: Any) -> dict:
        """What a resumed run needs to continue from ``model`` (see :mod:`.checkpoints`)."""
        n = self.config.n_envs
        return {"num_timesteps": int(model.num_timesteps), "episode_rows": self.n_episodes,
                "eval_rows": self.n_evals, "next_episode": [c + n for c in self.current],
                "wall_time_s": round(self.wall(), 3), "timing": self.timing, "last_eval_step": self.last_eval,
                "last_eval_score": self.last_score, "best_model": self.best_model, "config": self.config.as_dict(),
                "commit": self.commit, "sessions": self.sessions,
                "saved": utc_now()}

    def checkpoint(self, model: Any) -> Path:
        """Write a checkpoint of ``model`` now (its time counts neither as rollout nor training)."""
        t = time.perf_counter()
        self.last_checkpoint = model.num_timesteps
        folder = write_checkpoint(model, self.out, self.state(model))
        if self.config.keep_models:
            kept = self.out / KEPT_MODELS
            kept.mkdir(exist_ok=True)
            shutil.copyfile(folder / "model.zip", kept / f"{folder.name}.zip")
        self.t_mark += time.perf_counter() - t
        return folder

    def close(self) -> None:
        """Close the progress bar."""
        if self.bar is not None:
            self.bar.close()
