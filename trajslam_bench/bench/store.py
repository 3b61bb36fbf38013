"""An append-only result store keyed by episode identity: interrupted runs resume where they stopped.

One JSON line per finished episode (``records.jsonl``), written and flushed to disk as the
episode finishes, so a run killed at any moment keeps every episode it finished. The key of
an episode is its track and the track's version, the agent's level, name, version (for a
learned agent its weights' hash) and source (built-in, user, plugin, baseline folder), the
protocol seed and the episode index: change any of them (a new track version, retrained
weights, another agent under the same name) and the episode is run again; otherwise it is
read back.

Integrity:

* every line carries the SHA-256 of its key and record; a line whose checksum does not match
  (edited by hand, corrupted) or that is not JSON is **ignored with a warning naming its line
  number**, and its episode runs again. The checksum catches edits and damage, not a forger
  who recomputes it: the store is a cache of the run, not evidence;
* two lines with the same key and different records (timings aside) are an **error**
  (:class:`StoreError`, naming both line numbers): which one is right cannot be known;
  delete the wrong line, or start over (``--fresh``);
* a last line cut short (a kill mid-write) is cut off the file, with a warning, before
  anything is appended, so the next record starts on a line of its own;
* a finished episode whose record predates the efficiency fields (``distance_m``,
  ``discoveries``, ``progress``, ...) is not read back: it runs again, with a warning, and its
  new line supersedes the old one, so resuming a run that an older version started fills
  every field in;
* one writer at a time: :meth:`ResultStore.acquire` takes an exclusive ``flock`` on
  ``records.jsonl.lock`` (POSIX systems), and a second run on the same folder refuses with
  :class:`StoreLocked` before it scores anything. A process forked while the lock is held
  (a worker kept for later runs) closes its copy of the lock, so the lock ends when the
  writer releases it.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import warnings
import weakref
from pathlib import Path
from types import ModuleType
from typing import TextIO
from collections.abc import Iterable

from trajslam_bench.bench.records import EpisodeRecord

__all__ = ["ResultStore", "episode_key", "StoreError", "StoreLocked", "source_tag"]

_VOLATILE = ("wall_time_s", "timings_s")  # differ between two runs of one episode
_LOCKED: weakref.WeakSet[ResultStore] = weakref.WeakSet()  # the stores of this process that hold their lock


def _drop_inherited_locks() -> None:
    # a forked child shares the parent's open lock file, and with it the flock: a child that
    # outlives the parent's release (a kept worker) would hold the store locked
    for store in list(_LOCKED):
        if store._lock is not None:
            store._lock.close()
            store._lock = None
    _LOCKED.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_drop_inherited_locks)


class StoreError(RuntimeError):
    """A store that contradicts itself (two different records under one key)."""


class StoreLocked(StoreError):
    """Another process is writing to this store."""


def source_tag(source: str) -> str:
    """The part of an agent's source that names it in a store key (a baseline by its folder's name)."""
    kind, _, where = source.partition(" ")
    if kind == "baseline" and where:
        return f"baseline {Path(where).name}"
    return source


def episode_key(track: str, track_version: int, level: str, agent: str, agent_version: str, seed: int,
                episode: int, source: str = "built-in") -> str:
    """The store key of one episode (a string, stable across processes and machines)."""
    return f"{track}@{track_version}|{level}:{agent}@{agent_version}[{source_tag(source)}]|{int(seed)}|{int(episode)}"


def _digest(key: str, record: dict) -> str:
    body = json.dumps([key, record], sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(body.encode("utf-8")).hexdigest()


def _stale(record: dict) -> bool:
    """A finished episode's record written before records held the efficiency fields: it is scored again."""
    return record.get("status", "ok") == "ok" and "discoveries" not in record


def _same(a: dict, b: dict) -> bool:
    return {k: v for k, v in a.items() if k not in _VOLATILE} == {k: v for k, v in b.items() if k not in _VOLATILE}


class ResultStore:
    """Episode records on disk, appended one line at a time (see the module docstring).

    Args:
        path: the ``.jsonl`` file (created with its folder on first write).
        fresh: start empty: the file is emptied once this store holds the writer's lock
            (:meth:`acquire`), so a run still writing to it is never cut short.

    Raises:
        StoreError: two different records under one key (the message names the lines).
    """

    def __init__(self, path: str | Path, fresh: bool = False) -> None:
        self.path = Path(path)
        self._records: dict[str, EpisodeRecord] = {}
        self._lock: TextIO | None = None
        self._fresh = bool(fresh)
        if not self._fresh:
            self._read()

    @property
    def lock_path(self) -> Path:
        return self.path.with_name(self.path.name + ".lock")

    def _read(self) -> None:
        self._records.clear()
        if not self.path.exists():
            return
        rows: dict[str, tuple[int, dict]] = {}
        bad = []
        with open(self.path, "rb") as fh:
            data = fh.read()
        lines = data.split(b"\n")
        torn = not data.endswith(b"\n") and data != b""
        for number, raw in enumerate(lines, 1):
            if not raw.strip():
                continue
            try:
                row = json.loads(raw)
                key, record = row["key"], row["record"]
                if row.get("sha256") != _digest(key, record):
                    raise ValueError("checksum")
            except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError):
                if not (torn and number == len(lines)):  # a torn last line is repaired, not reported
                    bad.append(number)
                continue
            if key in rows:
                first, kept = rows[key]
                if _stale(kept) != _stale(record):  # an episode scored again by this version replaces its old record
                    if _stale(kept):
                        rows[key] = (number, record)
                    continue
                if not _same(kept, record):
                    raise StoreError(f"{self.path}: lines {first} and {number} hold different records of episode "
                                     f"{key}; delete the wrong line, or start over (--fresh)")
                continue
            rows[key] = (number, record)
        if bad:
            warnings.warn(f"{self.path}: ignored {len(bad)} unreadable or altered line(s) (checksum or JSON): "
                          f"line(s) {', '.join(map(str, bad[:20]))}{' ...' if len(bad) > 20 else ''}; their "
                          f"episodes run again", RuntimeWarning, stacklevel=3)
        stale = [k for k, (_, r) in rows.items() if _stale(r)]
        if stale:
            warnings.warn(f"{self.path}: {len(stale)} episode(s) were scored before records held the efficiency "
                          f"fields (distance, discoveries); they run again", RuntimeWarning, stacklevel=3)
        self._records = {k: EpisodeRecord.from_dict(r) for k, (_, r) in rows.items() if not _stale(r)}

    def __contains__(self, key: str) -> bool:
        return key in self._records

    def __len__(self) -> int:
        return len(self._records)

    def get(self, key: str) -> EpisodeRecord | None:
        return self._records.get(key)

    def records(self, keys: Iterable[str] | None = None) -> list[EpisodeRecord]:
        """Stored records (of ``keys``, in their order; missing ones skipped)."""
        if keys is None:
            return list(self._records.values())
        return [self._records[k] for k in keys if k in self._records]

    def acquire(self) -> None:
        """Become the store's only writer: lock it, read what is there now, repair a torn last line.

        Raises:
            StoreLocked: another process holds the lock (the message says which, when it can).
        """
        if self._lock is not None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(self.lock_path, "a+", encoding="utf-8")
        fcntl: ModuleType | None  # absent where the platform has no flock
        try:
            fcntl = importlib.import_module("fcntl")
        except ImportError:  # pragma: no cover - no flock: one writer is the user's to ensure
            fcntl = None
        if fcntl is not None:
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                fh.seek(0)
                holder = fh.read().strip() or "another process"
                fh.close()
                raise StoreLocked(f"{self.path} is being written by {holder}; wait for that run to finish, or "
                                  f"give this one another --out") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"process {os.getpid()}\n")
        fh.flush()
        self._lock = fh
        _LOCKED.add(self)
        if self._fresh:
            self._fresh = False
            if self.path.exists():
                self.path.write_bytes(b"")
        self._repair_tail()
        self._read()  # what another run appended since this store was opened

    def _repair_tail(self) -> None:
        if not self.path.exists():
            return
        with open(self.path, "rb+") as fh:
            data = fh.read()
            if not data or data.endswith(b"\n"):
                return
            cut = data.rfind(b"\n") + 1
            number = data.count(b"\n") + 1
            fh.truncate(cut)
            fh.flush()
            os.fsync(fh.fileno())
        warnings.warn(f"{self.path}: cut its incomplete last line {number} ({len(data) - cut} bytes, a write that "
                      f"was interrupted); that episode runs again", RuntimeWarning, stacklevel=3)

    def release(self) -> None:
        """Give up the writer's lock (appending again takes it again)."""
        if self._lock is not None:
            self._lock.close()  # closing the file releases its flock
            self._lock = None
            _LOCKED.discard(self)

    def add(self, key: str, record: EpisodeRecord) -> None:
        """Append one record and flush it to disk (taking the writer's lock first, if not held)."""
        self.add_many([(key, record)])

    def add_many(self, items: Iterable[tuple[str, EpisodeRecord]]) -> None:
        """Append ``(key, record)`` pairs with one flush to disk (taking the writer's lock first, if not held)."""
        self.acquire()
        items = list(items)
        lines = []
        for key, record in items:
            row = record.as_dict()
            lines.append(json.dumps({"key": key, "record": row, "sha256": _digest(key, row)}, allow_nan=False) + "\n")
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.writelines(lines)
            fh.flush()
            os.fsync(fh.fileno())
        self._records.update(items)
