"""Input and output helpers that every part of the suite shares: output files and strict JSON.

* Output files of the command line are checked before any work starts and written
  atomically. A long run that fails at its end because ``--json /no/such/dir/x.json``
  cannot be written loses everything; :func:`check_output` finds that out before the first
  episode, with a message that names the option. :func:`atomic_write_text` writes next to
  the target and renames, so a reader never sees half a file and a failed write leaves
  nothing behind.
* :func:`strict_json` makes a value strict JSON (RFC 8259: numpy types plain, no ``NaN``).
* :func:`git_commit` names the code that produced a file (manifests of runs and baselines).
"""

from __future__ import annotations

import math
import os
import subprocess
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["OutputError", "check_output", "check_output_dir", "atomic_write_text", "atomic_write_bytes",
           "IMAGE_SUFFIXES", "strict_json", "git_commit"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


class OutputError(ValueError):
    """An output path that cannot be written (the message names the option)."""


def _writable_dir(folder: Path) -> tuple[bool, str]:
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            return False, f"no part of {folder} exists"
        probe = probe.parent
    if not probe.is_dir():
        return False, f"{probe} is a file, not a folder"
    if not os.access(probe, os.W_OK | os.X_OK):
        return False, f"the folder {probe} is not writable"
    return True, ""


def check_output(path: str | os.PathLike, option: str, suffixes: tuple[str, ...] | None = None) -> Path:
    """Check that ``path`` can be written (its folder exists or can be created).

    Args:
        path: the output file.
        option: the command-line option it came from (for the message).
        suffixes: allowed suffixes (lower case), or ``None`` for any.

    Raises:
        OutputError: naming ``option``: a bad suffix, a folder in the way, no permission.
    """
    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise OutputError(f"{option}: {str(p)!r} must end in {', '.join(suffixes)}")
    if p.is_dir():
        raise OutputError(f"{option}: {str(p)!r} is a folder; give a file name")
    ok, why = _writable_dir(p.parent.resolve() if str(p.parent) else Path.cwd())
    if not ok:
        raise OutputError(f"{option}: cannot write {str(p)!r}: {why}")
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputError(f"{option}: cannot write {str(p)!r}: the file is read-only")
    return p


def check_output_dir(path: str | os.PathLike, option: str) -> Path:
    """Check that the folder ``path`` exists or can be created, and is writable."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{option}: {str(p)!r} is a file; give a folder")
    ok, why = _writable_dir(p.resolve())
    if not ok:
        raise OutputError(f"{option}: cannot write into {str(p)!r}: {why}")
    return p


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename (no ``.part`` left on failure)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename (no ``.part`` left on failure)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".part")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, p)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return p


def strict_json(value: Any) -> Any:
    """``value`` with numpy types made plain and non-finite floats made ``None``."""
    if is_dataclass(value) and not isinstance(value, type):
        value = asdict(value)
    if isinstance(value, dict):
        return {str(k): strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return strict_json(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def git_commit(path: str | Path | None = None) -> str | None:
    """The git commit of the checkout holding ``path`` (the package by default), if any.

    ``-dirty`` is appended when tracked files under ``path`` differ from the commit.
    """
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5, check=True).stdout.strip()
        # dirty means the scoring code differs from the commit: a regenerated leaderboard/ beside it does not count
        dirty = subprocess.run(["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no", "--", "."],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return out + ("-dirty" if dirty else "") if out else None
