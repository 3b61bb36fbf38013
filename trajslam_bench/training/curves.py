"""The training logs (per-episode and evaluation CSVs) and the learning-curve picture drawn from them."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

__all__ = ["EPISODE_FIELDS", "EVAL_FIELDS", "CsvLog", "moving_average", "plot_learning_curve", "read_csv",
           "save_figure"]

EPISODE_FIELDS = ("episode", "step", "worker", "episode_index", "return", "length", "collided", "coverage",
                  "rmse_position", "rmse_orientation", "rmse_landmarks", "wall_time_s")
EVAL_FIELDS = ("step", "episodes", "return", "collided", "coverage", "rmse_position", "rmse_orientation",
               "rmse_landmarks", "wall_time_s")


class CsvLog:
    """An append-only CSV file that can be cut back to its first ``n`` rows (for resuming)."""

    def __init__(self, path: str | Path, fields: Sequence[str]) -> None:
        self.path = Path(path)
        self.fields = tuple(fields)

    def rows(self) -> int:
        if not self.path.exists():
            return 0
        with open(self.path, newline="") as fh:
            return max(sum(1 for _ in fh) - 1, 0)

    def start(self, keep_rows: int | None = None) -> None:
        """Create the file with its header, or keep its header and first ``keep_rows`` rows."""
        if keep_rows is None or not self.path.exists():
            self._write([])
            return
        with open(self.path, newline="") as fh:
            lines = fh.readlines()
        self._write(lines[1:1 + keep_rows])

    def _write(self, body: list[str]) -> None:
        tmp = self.path.with_name(self.path.name + ".part")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "w", newline="") as fh:
            csv.writer(fh).writerow(self.fields)
            fh.writelines(body)
        os.replace(tmp, self.path)

    def append(self, row: Mapping[str, object]) -> None:
        with open(self.path, "a", newline="") as fh:
            csv.writer(fh).writerow([_cell(row.get(f)) for f in self.fields])


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "" if not np.isfinite(v) else f"{float(v):.6g}"
    return str(v)


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a log written by :class:`CsvLog` as float arrays (empty cells are NaN)."""
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        names = reader.fieldnames or []
    return {n: np.array([float(r[n]) if r[n] != "" else np.nan for r in rows]) for n in names}


def moving_average(x: Iterable[float], window: int = 20) -> np.ndarray:
    """Trailing mean over the last ``window`` values (fewer at the start), NaNs skipped."""
    x = np.asarray(list(x), float)
    out = np.full(len(x), np.nan)
    for i in range(len(x)):
        seg = x[max(0, i - window + 1): i + 1]
        seg = seg[np.isfinite(seg)]
        if len(seg):
            out[i] = seg.mean()
    return out


def plot_learning_curve(episodes_csv: str | Path, eval_csv: str | Path | None, path: str | Path, level: str,
                        title: str = "", window: int = 20) -> Path:
    """Draw the learning curve: episode return and the level's metric, moving average over ``window`` episodes.

    The upper panel is the training return per episode (faint) and its moving average; the
    lower panel the level's benchmark metric (landmark RMSE for the low level, landmark
    coverage for the high level) per training episode and at each held-out evaluation.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = read_csv(episodes_csv)
    ev = read_csv(eval_csv) if eval_csv is not None and Path(eval_csv).exists() else {}
    metric, label = (("rmse_landmarks", "landmark RMSE (m)") if level == "low"
                     else ("coverage", "landmark coverage (%)"))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    x = ep.get("step", np.array([]))
    if len(x):
        a1.plot(x, ep["return"], color="0.8", lw=0.6, label="episode return")
        a1.plot(x, moving_average(ep["return"], window), color="C0", lw=1.6,
                label=f"moving average ({window} episodes)")
        a2.plot(x, ep[metric], color="0.8", lw=0.6, label="training episode")
        a2.plot(x, moving_average(ep[metric], window), color="C0", lw=1.6, label=f"moving average ({window} episodes)")
    if ev and len(ev.get("step", [])):
        a1.plot(ev["step"], ev["return"], "o-", color="C3", ms=4, lw=1, label="held-out evaluation (deterministic)")
        a2.plot(ev["step"], ev[metric], "o-", color="C3", ms=4, lw=1, label="held-out evaluation (deterministic)")
    a1.set_ylabel("return per episode")
    a2.set_ylabel(label)
    a2.set_xlabel("environment steps")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="best")
    if level == "low":
        # collisions (-2000) would squash the scale: show the collision-free range
        finite = ep.get("return", np.array([]))
        finite = finite[np.isfinite(finite)] if len(finite) else finite
        if len(finite):
            lo, hi = np.percentile(finite, [5, 100])
            if hi > lo:
                a1.set_ylim(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo))
    fig.suptitle(title or f"TD3, {level} level")
    fig.tight_layout()
    return save_figure(fig, path)


def save_figure(fig, path: str | Path) -> Path:
    """Save a Matplotlib figure through a temporary file and a rename, then close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    tmp = path.with_name(path.stem + ".part" + path.suffix)
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path
