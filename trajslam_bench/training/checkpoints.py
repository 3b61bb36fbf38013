"""A training run's checkpoints: ``OUT/checkpoints/step-N/`` (model and replay buffer) and ``latest.json``.

A checkpoint is written to ``step-N.part`` and renamed when complete; ``latest.json``
(written atomically after the rename) names the last complete one and holds the state a
resumed run continues from (step count, log rows, the episode each worker plays next, wall
time, the configuration).
"""

from __future__ import annotations

import datetime as _dt
import json
import shutil
from pathlib import Path
from typing import Any

__all__ = ["TrainingError", "CHECKPOINTS", "LATEST", "latest_checkpoint", "write_checkpoint", "utc_now"]

CHECKPOINTS = "checkpoints"
LATEST = "latest.json"


class TrainingError(RuntimeError):
    """A training run that cannot start or continue (bad resume, NaN, nothing to resume)."""


def utc_now() -> str:
    """The time now, UTC, to the second (ISO 8601), as checkpoints and manifests record it."""
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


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


def write_checkpoint(model: Any, out: Path, state: dict[str, Any]) -> Path:
    """Save ``model`` and its replay buffer as ``out/checkpoints/step-N`` and name it in ``latest.json``.

    ``state`` (without ``dir``, which this fills in) is what a resumed run reads back; the
    older checkpoints are removed once the new one is complete.
    """
    from trajslam_bench.io import atomic_write_text, strict_json

    root = out / CHECKPOINTS
    name = f"step-{model.num_timesteps:09d}"
    folder = root / name
    tmp = root / (name + ".part")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    model.save(tmp / "model.zip")
    model.save_replay_buffer(tmp / "replay_buffer.pkl")
    shutil.rmtree(folder, ignore_errors=True)
    tmp.rename(folder)
    atomic_write_text(root / LATEST, json.dumps(strict_json({"dir": name, **state}), indent=1))
    for old in root.glob("step-*"):
        if old.name != name:
            shutil.rmtree(old, ignore_errors=True)
    return folder
