"""Plain-text listings of the command line: tracks and agents."""

from __future__ import annotations

from collections.abc import Sequence

from trajslam_bench.bench.tracks import Track
from trajslam_bench.registry import AgentSpec

__all__ = ["format_tracks", "format_agents"]


def _table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*header), fmt.format(*("-" * w for w in widths))] + [fmt.format(*r) for r in rows]
    return "\n".join(line.rstrip() for line in lines)


def format_tracks(tracks: Sequence[Track]) -> str:
    """One line per track: name, version, level, scenario, partner, ranking metric, protocol."""
    rows = [[t.name, f"v{t.version}", t.level, t.scenario_name, t.partner,
             f"{t.metric} ({'max' if t.higher_is_better else 'min'})", f"{len(t.seeds)}x{t.episodes}",
             t.thesis or "-", t.description] for t in tracks]
    return _table(["track", "ver", "level", "scenario", "partner", "ranked by", "seeds x eps", "thesis",
                   "description"], rows)


def format_agents(specs: Sequence[AgentSpec]) -> str:
    """One line per agent; privileged agents read ground truth, learned ones carry weights."""
    rows = [[s.level, s.name, "yes" if s.privileged else "no", "yes" if s.learned else "no", s.version, s.source,
             s.description] for s in specs]
    return _table(["level", "name", "privileged", "learned", "version", "source", "description"], rows)
