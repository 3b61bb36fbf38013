"""Benchmark scores of a trained agent, read from a leaderboard's records, for its manifest and reports.

``trajslam-bench leaderboard --tracks ... --agents td3,... --out DIR`` writes every scored
episode to ``DIR/records.csv``; :func:`track_scores` turns those rows into per-seed means,
and :func:`attach_scores` stores them in a baseline's ``manifest.json`` (the weights and
their hash stay as they are).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from collections.abc import Iterable

import numpy as np

from trajslam_bench.io import atomic_write_text, strict_json
from trajslam_bench.bench.tracks import get_track
from trajslam_bench.training.evaluation import HIGHER_IS_BETTER

__all__ = ["track_scores", "attach_scores", "per_seed_wins"]

_METRICS = {"low": ("rmse_landmarks", "rmse_position", "rmse_orientation", "collided"),
            "high": ("coverage", "explored_share", "rmse_landmarks", "collided")}


def _rows(records_csv: str | Path) -> list[dict]:
    with open(records_csv, newline="") as fh:
        return list(csv.DictReader(fh))


def _value(row: dict, key: str) -> float:
    v = row.get(key, "")
    if key == "collided":
        return 1.0 if v in ("True", "true", "1") else 0.0
    return float(v) if v not in ("", None) else float("nan")


def track_scores(records_csv: str | Path, agent: str, tracks: Iterable[str] | None = None) -> dict:
    """``{track: {"seeds": {seed: {metric: mean}}, "mean": {metric: mean of the seed means}, "episodes": n}}``.

    Only the rows of ``agent`` at each track's level that scored (status ``ok``) count;
    ``collided`` is the share of episodes that ended on a collision.
    """
    rows = [r for r in _rows(records_csv) if r.get("status", "ok") == "ok"]
    names = list(tracks) if tracks is not None else sorted({r["track"] for r in rows})
    out: dict = {}
    for name in names:
        track = get_track(name)
        mine = [r for r in rows if r["track"] == name and r[track.level] == agent]
        if not mine:
            continue
        seeds: dict = {}
        for seed in track.seeds:
            sub = [r for r in mine if int(r["seed"]) == seed]
            if sub:
                seeds[str(seed)] = {m: float(np.nanmean([_value(r, m) for r in sub])) for m in _METRICS[track.level]}
                seeds[str(seed)]["episodes"] = len(sub)
        mean = {m: float(np.nanmean([s[m] for s in seeds.values()])) for m in _METRICS[track.level]}
        out[name] = {"version": track.version, "partner": track.partner, "seeds": seeds, "mean": mean,
                     "episodes": len(mine)}
    return out


def per_seed_wins(records_csv: str | Path, agent: str, other: str, track: str, metric: str) -> tuple[int, int]:
    """On how many of the track's seeds ``agent``'s per-seed mean of ``metric`` beats ``other``'s: ``(wins, seeds)``."""
    t = get_track(track)
    a = track_scores(records_csv, agent, [track]).get(track)
    b = track_scores(records_csv, other, [track]).get(track)
    if a is None or b is None:
        raise KeyError(f"{records_csv}: no episodes of {agent if a is None else other!r} on {track}")
    better_high = t.higher_is_better if metric == t.metric else metric in HIGHER_IS_BETTER
    seeds = sorted(set(a["seeds"]) & set(b["seeds"]))
    wins = sum((a["seeds"][s][metric] > b["seeds"][s][metric]) if better_high
               else (a["seeds"][s][metric] < b["seeds"][s][metric]) for s in seeds)
    return wins, len(seeds)


def attach_scores(manifest: str | Path, records_csv: str | Path, tracks: Iterable[str] | None = None) -> dict:
    """Write the agent's benchmark scores (:func:`track_scores`) into ``manifest`` under ``"scores"``."""
    path = Path(manifest)
    data = json.loads(path.read_text())
    scores = track_scores(records_csv, data["name"], tracks)
    scores = {k: v for k, v in scores.items() if get_track(k).level == data["level"]}
    if not scores:
        raise KeyError(f"{records_csv}: no scored episodes of the {data['level']}-level agent {data['name']!r}")
    data["scores"] = scores
    atomic_write_text(path, json.dumps(strict_json(data), indent=1) + "\n")
    return scores
