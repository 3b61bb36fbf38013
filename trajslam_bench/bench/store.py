"""An append-only result store keyed by episode identity: interrupted runs resume where they stopped.

One JSON line per finished episode (``records.jsonl``), written and flushed to disk as the
episode finishes, so a run killed at any moment keeps every episode it finished (a line
cut short by the kill is ignored on reading). The key of an episode is its track and the
track's version, the agent's level, name and version, the protocol seed and the episode
index: change any of them (a new track version, retrained weights) and the episode is
run again; otherwise it is read back.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from collections.abc import Iterable

from trajslam_bench.bench.records import EpisodeRecord

__all__ = ["ResultStore", "episode_key"]


def episode_key(track: str, track_version: int, level: str, agent: str, agent_version: str, seed: int,
                episode: int) -> str:
    """The store key of one episode (a string, stable across processes and machines)."""
    return f"{track}@{track_version}|{level}:{agent}@{agent_version}|{int(seed)}|{int(episode)}"


class ResultStore:
    """Episode records on disk, appended one line at a time.

    Args:
        path: the ``.jsonl`` file (created with its folder on first write).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._records: dict[str, EpisodeRecord] = {}
        if self.path.exists():
            self._read()

    def _read(self) -> None:
        with open(self.path, encoding="utf-8") as fh:
            for line in fh:
                line = line.strip()
                if not line:
                    continue
                try:
                    row = json.loads(line)
                    self._records[row["key"]] = EpisodeRecord.from_dict(row["record"])
                except (json.JSONDecodeError, KeyError, TypeError):
                    continue  # a line cut short by a kill: that episode runs again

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

    def add(self, key: str, record: EpisodeRecord) -> None:
        """Append one record and flush it to disk."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = json.dumps({"key": key, "record": record.as_dict()}, allow_nan=False)
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        self._records[key] = record
