"""Held-out evaluation of a model under training, and one episode's metrics from its step infos."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["evaluate_policy", "episode_metrics", "INFO_KEYS", "LEVEL_METRIC", "HIGHER_IS_BETTER"]

INFO_KEYS = ("collided", "coverage", "rmse_position", "rmse_orientation", "rmse_landmarks")
"""The step-info entries an episode's metrics are computed from."""

LEVEL_METRIC = {"low": "rmse_landmarks", "high": "coverage"}
"""The score a level's evaluations are judged by (the one its tracks rank by)."""

HIGHER_IS_BETTER = frozenset({"coverage", "explored_share"})
"""The metrics where more is better; lower is better for the rest (the RMSEs)."""


def episode_metrics(infos: list[dict], total: float, steps: int) -> dict[str, float]:
    """Return, length, collision, final coverage and the mean RMSEs of one episode's step infos."""
    def mean(key: str) -> float:
        vals = [float(i[key]) for i in infos if key in i and i[key] is not None and np.isfinite(float(i[key]))]
        return float(np.mean(vals)) if vals else float("nan")

    last = infos[-1] if infos else {}
    return {"return": float(total), "length": int(steps), "collided": bool(any(i.get("collided") for i in infos)),
            "coverage": float(last.get("coverage", float("nan"))), "rmse_position": mean("rmse_position"),
            "rmse_orientation": mean("rmse_orientation"), "rmse_landmarks": mean("rmse_landmarks")}


def evaluate_policy(model: Any, env: Any, seeds: list[int]) -> dict[str, float]:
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
        rows.append(episode_metrics(infos, total, steps))
    out = {k: float(np.nanmean([r[k] for r in rows])) if any(np.isfinite(r[k]) for r in rows) else float("nan")
           for k in ("return", "coverage", "rmse_position", "rmse_orientation", "rmse_landmarks")}
    out["collided"] = float(np.mean([r["collided"] for r in rows]))
    out["episodes"] = len(rows)
    return out
