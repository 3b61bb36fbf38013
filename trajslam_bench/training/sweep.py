"""Training sweeps: one :func:`~trajslam_bench.training.train.train` run per training seed, locally or on Ray.

The field reports a learned agent over several training seeds, not one. A sweep runs the
same :class:`~trajslam_bench.training.config.TrainConfig` once per seed, each into its own
folder ``OUT/seed-S`` laid out exactly as a single ``trajslam-bench train`` run (weights,
manifest, CSV logs, checkpoints, learning curve), and then draws the runs' held-out
evaluations together: the mean over seeds and its spread (min to max), per evaluation step.

Backends:

* ``"local"``: the runs one after the other in this process (each already uses
  ``n_envs`` processes).
* ``"ray"``: one Ray task per seed, each reserving ``n_envs`` CPUs, on a local Ray instance
  or the cluster of ``address`` (see :func:`trajslam_bench.bench.ray_backend.ray_session`).
  Each task writes its run folder where it runs, so on a multi-node cluster ``OUT`` must
  be a shared file system; a task first checks that its worker runs the driver's code.
  A run interrupted with the rest of the sweep resumes with ``resume=True`` (runs that had
  finished are read back, not trained again).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from collections.abc import Sequence

import numpy as np

from trajslam_bench.training.config import TrainConfig
from trajslam_bench.io import atomic_write_text
from trajslam_bench.training.curves import read_csv, save_figure
from trajslam_bench.training.evaluation import LEVEL_METRIC
from trajslam_bench.training.train import TrainResult, train

__all__ = ["SweepResult", "sweep", "summarise_sweep", "SWEEP_BACKENDS"]

SWEEP_BACKENDS = ("local", "ray")


@dataclass
class SweepResult:
    """The runs of a sweep and the files that summarise them."""

    runs: dict[int, TrainResult]
    summary_csv: Path
    summary_json: Path
    curve: Path


def _run_config(config: TrainConfig, seed: int) -> TrainConfig:
    return replace(config, seed=int(seed), out=str(Path(config.out) / f"seed-{int(seed)}"))


def _train_one(config: TrainConfig, resume: bool, progress: bool = False) -> TrainResult:
    """One run of the sweep; with ``resume``, a finished run is read back and an interrupted one continued."""
    out = Path(config.out)
    if resume and (out / "model.zip").exists() and (out / "manifest.json").exists():
        manifest = json.loads((out / "manifest.json").read_text())
        if manifest.get("steps", -1) >= config.steps or manifest.get("stopped_by"):
            return TrainResult(out, out / "model.zip", out / "manifest.json", int(manifest["steps"]),
                               int(manifest.get("episodes", 0)), float(manifest.get("wall_time_s", 0.0)),
                               dict(manifest.get("eval", {})))
    from trajslam_bench.training.train import latest_checkpoint

    return train(config, resume=resume and latest_checkpoint(out) is not None, progress=progress)


def _train_task(config: TrainConfig, resume: bool, fingerprint: str) -> TrainResult:
    from trajslam_bench.bench.ray_backend import CodeMismatch, code_fingerprint

    if code_fingerprint() != fingerprint:
        raise CodeMismatch(f"this Ray worker runs other trajslam-bench code ({code_fingerprint()}) than the driver "
                           f"({fingerprint}); install the driver's version on every node")
    return _train_one(config, resume)


def sweep(config: TrainConfig, seeds: Sequence[int], *, backend: str = "local", address: str | None = None,
          resume: bool = False, progress: bool = True) -> SweepResult:
    """Train ``config`` once per seed in ``seeds`` (into ``config.out/seed-S``) and summarise the runs.

    Args:
        config: the run; its ``seed`` and ``out`` are replaced per run.
        seeds: training seeds (distinct; none may be the held-out ``eval_seed``).
        backend: ``"local"`` (one run after the other) or ``"ray"`` (one Ray task per seed).
        address: the Ray cluster (default ``$RAY_ADDRESS``; without either, a local instance
            with the CPUs this process may use is started and shut down).
        resume: continue interrupted runs from their checkpoints; finished runs are kept.
        progress: a progress bar per run (local backend only; Ray tasks run quietly).

    Raises:
        ValueError: no seeds, repeated seeds, an unknown backend, or a run config that
            :class:`TrainConfig` refuses.
        ImportError: ``backend="ray"`` without Ray (the message says how to install it).
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("a sweep needs at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"repeated seeds in {seeds}")
    if backend not in SWEEP_BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; one of {', '.join(SWEEP_BACKENDS)}")
    configs = {s: _run_config(config, s) for s in seeds}  # replace() validates each
    Path(config.out).mkdir(parents=True, exist_ok=True)
    if backend == "local":
        runs = {}
        for s, c in configs.items():
            if progress:
                print(f"training seed {s} of {seeds} into {c.out}", flush=True)
            runs[s] = _train_one(c, resume, progress)
    else:
        from trajslam_bench.bench.ray_backend import code_fingerprint, ray_session

        with ray_session(address) as ray:
            remote = ray.remote(_train_task)
            fingerprint = code_fingerprint()
            refs = {s: remote.options(num_cpus=int(c.n_envs), max_retries=0).remote(c, resume, fingerprint)
                    for s, c in configs.items()}
            runs = {s: ray.get(ref) for s, ref in refs.items()}
    csv_path, json_path, curve = summarise_sweep(config.out, runs, config.level,
                                                 title=f"TD3 {config.level} level on {config.scenario}, "
                                                       f"{len(seeds)} training seeds (reward {config.reward})")
    return SweepResult(runs, csv_path, json_path, curve)


def summarise_sweep(out: str | Path, runs: dict[int, TrainResult], level: str,
                    title: str = "") -> tuple[Path, Path, Path]:
    """Write ``sweep.csv`` (per evaluation step: mean, min, max over seeds), ``sweep.json`` and ``sweep.png``.

    Only the evaluation steps every run reached are summarised (a run stopped early by
    ``max_minutes`` shortens the table, it does not bias its tail).
    """
    out = Path(out)
    metric = LEVEL_METRIC[level]
    evals = {s: read_csv(Path(r.out) / "eval.csv") for s, r in runs.items()}
    common = sorted(set.intersection(*(set(e.get("step", np.array([])).astype(int).tolist()) for e in evals.values())))
    rows = []
    for step in common:
        row = {"step": step}
        for key in ("return", metric):
            values = np.array([float(e[key][np.flatnonzero(e["step"].astype(int) == step)[-1]])
                               for e in evals.values()])
            row.update({f"{key}_mean": float(values.mean()), f"{key}_min": float(values.min()),
                        f"{key}_max": float(values.max())})
        rows.append(row)
    fields = ["step"] + [f"{k}_{s}" for k in ("return", metric) for s in ("mean", "min", "max")]
    csv_path = out / "sweep.csv"
    lines = [",".join(fields)] + [",".join(f"{r[f]:.6g}" for f in fields) for r in rows]
    atomic_write_text(csv_path, "\n".join(lines) + "\n")
    summary = {"level": level, "metric": metric, "seeds": sorted(runs),
               "runs": {str(s): {"out": str(r.out), "steps": r.steps, "episodes": r.episodes,
                                 "wall_time_s": r.wall_time_s, "eval": r.eval} for s, r in sorted(runs.items())},
               "final": rows[-1] if rows else None}
    json_path = out / "sweep.json"
    atomic_write_text(json_path, json.dumps(summary, indent=2, default=float) + "\n")
    curve = _plot(out / "sweep.png", evals, rows, metric, title or f"TD3 {level} level, {len(runs)} seeds")
    return csv_path, json_path, curve


def _plot(path: Path, evals: dict, rows: list[dict], metric: str, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    label = "landmark RMSE (m)" if metric == "rmse_landmarks" else "landmark coverage (%)"
    fig, axes = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for ax, key, ylabel in zip(axes, ("return", metric), ("held-out return per episode", label), strict=False):
        for _s, e in sorted(evals.items()):
            if len(e.get("step", [])):
                ax.plot(e["step"], e[key], color="0.75", lw=0.8)
        if rows:
            x = [r["step"] for r in rows]
            ax.fill_between(x, [r[f"{key}_min"] for r in rows], [r[f"{key}_max"] for r in rows], color="C0",
                            alpha=0.25, label="min to max over seeds")
            ax.plot(x, [r[f"{key}_mean"] for r in rows], "o-", color="C0", ms=3, label="mean over seeds")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("environment steps")
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)
