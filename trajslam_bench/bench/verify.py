"""``trajslam-bench verify``: re-score a leaderboard's stored episodes and say how close they come.

A leaderboard folder holds every episode's record (``records.json.gz``) and the manifest of
the run that produced them, with the software stack and the CPU that scored
(:mod:`trajslam_bench.fingerprint`). :func:`verify_leaderboard` draws a stratified sample of
the records (every track and agent, the seeds spread over each track), scores those
episodes again on this machine, and compares:

* **per episode**: ``exact`` (every metric, per-trajectory ones and the efficiency fields
  ``distance_m``, ``discoveries``, ``progress``, ... included, bit for bit; a record written
  before those fields existed is compared on the fields it has),
  ``last-digits`` (every number within a relative :data:`RTOL` = 1e-9, every flag and
  count equal), or ``diverged`` (named, with the fields that differ). A record edited by
  hand shows up as diverged;
* **per track and agent**: the mean that the leaderboard ranks by, with the sampled
  episodes replaced by their re-scored values, against the committed 95 % interval;
* **the environment**: what differs between this stack and CPU and the manifest's.

It passes when at least ``min_match`` (default :data:`MIN_MATCH`, 99 %) of the sampled
episodes are exact or last-digits and every re-scored mean lies inside its interval.

Wall times and error texts are not compared (they name this machine's timings and paths).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from trajslam_bench.bench import stats
from trajslam_bench.bench.records import EpisodeRecord

__all__ = ["RTOL", "MIN_MATCH", "EpisodeCheck", "MeanCheck", "VerifyReport", "compare_records", "sample_records",
           "verify_leaderboard", "format_report"]

RTOL = 1e-9
"""Relative tolerance of a ``last-digits`` match (1e-9: far above float64 rounding, far below any score)."""
MIN_MATCH = 0.99
"""Share of sampled episodes that must be exact or last-digits for ``verify`` to pass."""
_IGNORED = {"wall_time_s", "timings_s", "error"}


@dataclass
class EpisodeCheck:
    """One re-scored episode against its stored record."""

    track: str
    agent: str
    seed: int
    episode: int
    verdict: str  # "exact", "last-digits" or "diverged"
    max_rel: float = 0.0
    differences: list[str] = field(default_factory=list)

    @property
    def matches(self) -> bool:
        return self.verdict in ("exact", "last-digits")


@dataclass
class MeanCheck:
    """A track-by-agent mean re-scored against the committed 95 % interval."""

    track: str
    agent: str
    metric: str
    committed: float
    rescored: float
    interval: tuple[float, float]
    sampled: int

    @property
    def inside(self) -> bool:
        lo, hi = self.interval
        if not (math.isfinite(lo) and math.isfinite(hi)):
            return math.isclose(self.committed, self.rescored, rel_tol=RTOL) or (
                math.isnan(self.committed) and math.isnan(self.rescored))
        return lo <= self.rescored <= hi


@dataclass
class VerifyReport:
    """What :func:`verify_leaderboard` found."""

    folder: str
    episodes: list[EpisodeCheck]
    means: list[MeanCheck]
    environment: list[str]
    notes: list[str]
    min_match: float = MIN_MATCH

    @property
    def match_share(self) -> float:
        return sum(e.matches for e in self.episodes) / max(1, len(self.episodes))

    @property
    def passed(self) -> bool:
        return bool(self.episodes) and self.match_share >= self.min_match and all(m.inside for m in self.means)

    def counts(self) -> dict[str, int]:
        out = {"exact": 0, "last-digits": 0, "diverged": 0}
        for e in self.episodes:
            out[e.verdict] += 1
        return out

    def as_dict(self) -> dict:
        from trajslam_bench.io import strict_json

        return strict_json({"folder": self.folder, "passed": self.passed, "match_share": self.match_share,
                            "min_match": self.min_match, "rtol": RTOL, "counts": self.counts(),
                            "episodes": [e.__dict__ | {"matches": e.matches} for e in self.episodes],
                            "means": [m.__dict__ | {"inside": m.inside} for m in self.means],
                            "environment": self.environment, "notes": self.notes})


def _agent_of(record: dict, level: str) -> str:
    return record["high"] if level == "high" else record["low"]


def compare_records(stored: dict, rescored: dict, rtol: float = RTOL) -> tuple[str, float, list[str]]:
    """``(verdict, largest relative difference, differing fields)`` of two records' dictionaries.

    Numbers are ``exact`` when equal, ``last-digits`` when within ``rtol`` relative (``None``
    and NaN equal each other only); anything else, a flag, a count, a string or a missing
    entry that differs makes the pair ``diverged``. Fields only one side has (written by
    another version of the suite) are not compared.
    """
    worst = 0.0
    diffs: list[str] = []
    close: list[str] = []

    def walk(a: Any, b: Any, path: str) -> None:
        nonlocal worst
        if isinstance(a, dict) and isinstance(b, dict):
            for k in a:
                if k in b and not (path == "" and k in _IGNORED):
                    walk(a[k], b[k], f"{path}.{k}" if path else k)
        elif isinstance(a, list) and isinstance(b, list):
            if len(a) != len(b):
                diffs.append(f"{path}: {len(a)} entries stored, {len(b)} re-scored")
            for i, (x, y) in enumerate(zip(a, b, strict=False)):
                walk(x, y, f"{path}[{i}]")
        elif isinstance(a, bool) or isinstance(b, bool) or isinstance(a, int) and isinstance(b, int):
            if a != b:
                diffs.append(f"{path}: {a} stored, {b} re-scored")
        elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
            x, y = float(a), float(b)
            if x == y or (math.isnan(x) and math.isnan(y)):
                return
            rel = abs(x - y) / max(abs(x), abs(y))
            worst = max(worst, rel)
            (close if rel <= rtol else diffs).append(f"{path}: {x:.10g} stored, {y:.10g} re-scored")
        elif a != b:
            diffs.append(f"{path}: {a!r} stored, {b!r} re-scored")

    walk(stored, rescored, "")
    verdict = "diverged" if diffs else "last-digits" if close else "exact"
    return verdict, worst, diffs


def sample_records(records: Sequence[dict], n: int, levels: Mapping[str, str], seed: int = 0) -> list[dict]:
    """A stratified sample of ``n`` records: every (track, agent), the seeds spread over each track.

    ``levels`` maps each track to its level (which names the agent under test). The
    draw is a pure function of ``records``, ``n`` and ``seed``. ``n`` at or above the number
    of records gives them all.
    """
    if n >= len(records):
        return list(records)
    rng = np.random.default_rng(seed)
    strata: dict[tuple[str, str], dict[int, list[dict]]] = {}
    for r in records:
        strata.setdefault((r["track"], _agent_of(r, levels[r["track"]])), {}).setdefault(int(r["seed"]), []).append(r)
    keys = sorted(strata)
    per_track_rank: dict[tuple[str, str], int] = {}
    for k in keys:  # the agent's position among its track's agents
        per_track_rank[k] = sum(1 for j in keys if j[0] == k[0] and j < k)
    base, extra = divmod(n, len(keys))
    order = list(rng.permutation(len(keys)))
    out: list[dict] = []
    for pos, i in enumerate(order):
        key = keys[i]
        seeds = sorted(strata[key])
        picks = base + (1 if pos < extra else 0)
        # consecutive agents of a track start at different seeds, so a track's picks cover its seeds
        start = per_track_rank[key] * max(1, base)
        for j in range(picks):
            eps = strata[key][seeds[(start + j) % len(seeds)]]
            taken = {id(r) for r in out}
            free = [r for r in eps if id(r) not in taken] or eps
            out.append(free[int(rng.integers(len(free)))])
    return out


def _committed_means(track, by_agent: dict[str, list[EpisodeRecord]]) -> dict[str, dict]:
    matrices = {a: stats.score_matrix(recs, track.metric, track.seeds)[0] for a, recs in by_agent.items()}
    return stats.interval_estimates(matrices)


def verify_leaderboard(folder: str | Path = "leaderboard", sample: int = 100, workers: int | None = None,
                       min_match: float = MIN_MATCH, seed: int = 0, progress: bool = True) -> VerifyReport:
    """Re-score a stratified sample of ``folder``'s episodes here; the report (see the module docstring).

    Args:
        folder: a leaderboard folder (``records.json.gz`` and ``manifest.json``).
        sample: episodes to re-score (at least one per track and agent when possible; at
            or above the number stored, every one).
        workers: worker processes (default: the CPUs available).
        min_match: share of episodes that must be exact or last-digits.
        seed: the sample's draw.

    Raises:
        FileNotFoundError: the folder has no records.
        ValueError: ``sample`` below 1, or records of tracks this version does not define.
    """
    from trajslam_bench.bench.harness import EpisodeTask, evaluate
    from trajslam_bench.bench.leaderboard import RECORDS_JSON, load_records
    from trajslam_bench.bench.tracks import get_track
    from trajslam_bench.fingerprint import environment_fingerprint, fingerprint_differences
    from trajslam_bench.registry import agent_spec

    folder = Path(folder)
    if sample < 1:
        raise ValueError(f"--sample must be >= 1, got {sample}")
    if not (folder / RECORDS_JSON).is_file():
        raise FileNotFoundError(f"{folder}: no {RECORDS_JSON} here (not a leaderboard folder?)")
    records = load_records(folder)
    manifest_path = folder / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {}
    notes: list[str] = []
    if not manifest:
        notes.append(f"{folder}: no manifest.json; the environment cannot be compared")

    tracks = {}
    recorded_versions = {t["name"]: t.get("version") for t in manifest.get("tracks", [])}
    recorded_digests = {t["name"]: t.get("config_digest") for t in manifest.get("tracks", [])}
    sources = {t["name"]: t.get("source") or "" for t in manifest.get("tracks", [])}
    for name in sorted({r["track"] for r in records}):
        try:
            # an arena file's track is rebuilt from the file it was scored on
            tracks[name] = get_track(sources.get(name) or name)
        except KeyError as exc:
            raise ValueError(f"{folder}: records of track {name!r}, which this version does not define") from exc
        if recorded_versions.get(name) not in (None, tracks[name].version):
            notes.append(f"track {name}: version {recorded_versions[name]} recorded, {tracks[name].version} here "
                         f"(the episodes are expected to differ)")
        elif recorded_digests.get(name) not in (None, tracks[name].config_digest()):
            notes.append(f"track {name}: its episode configuration changed since the records were written "
                         f"(digest {recorded_digests[name]} recorded, {tracks[name].config_digest()} here) "
                         f"at the same version {tracks[name].version}")
    levels = {n: t.level for n, t in tracks.items()}
    recorded_agents = {(a["level"], a["name"]): a for a in manifest.get("agents", [])}

    picked = sample_records(records, sample, levels, seed)
    tasks, specs = [], {}
    for r in picked:
        track = tracks[r["track"]]
        agent = _agent_of(r, track.level)
        if (track.level, agent) not in specs:
            spec = agent_spec(track.level, agent)
            specs[(track.level, agent)] = spec
            then = recorded_agents.get((track.level, agent))
            if then is not None:
                # the version is a learned agent's weights hash; paths differ from machine to machine
                if then.get("version") != spec.version:
                    notes.append(f"agent {track.level}:{agent}: version {then.get('version')} recorded, "
                                 f"{spec.version} here")
        tasks.append(EpisodeTask(track, specs[(track.level, agent)], int(r["seed"]), int(r["episode"])))
    rescored = evaluate(tasks, store=None, workers=workers, progress=progress)

    checks = []
    for r, new in zip(picked, rescored, strict=True):
        verdict, rel, diffs = compare_records(r, new.as_dict())
        checks.append(EpisodeCheck(r["track"], _agent_of(r, levels[r["track"]]), int(r["seed"]), int(r["episode"]),
                                   verdict, rel, diffs))

    means = []
    replaced = {(r["track"], r["high"], r["low"], r["seed"], r["episode"]): new
                for r, new in zip(picked, rescored, strict=True)}
    for name, track in tracks.items():
        stored: dict[str, list[EpisodeRecord]] = {}
        now: dict[str, list[EpisodeRecord]] = {}
        for r in records:
            if r["track"] != name:
                continue
            agent = _agent_of(r, track.level)
            rec = EpisodeRecord.from_dict(r)
            stored.setdefault(agent, []).append(rec)
            now.setdefault(agent, []).append(replaced.get(rec.key, rec))
        committed = _committed_means(track, stored)
        for agent in sorted(stored):
            if not any(c.track == name and c.agent == agent for c in checks):
                continue
            m_now = stats.score_matrix(now[agent], track.metric, track.seeds)[0]
            value = float(np.nanmean(np.nanmean(m_now, axis=0))) if np.isfinite(m_now).any() else float("nan")
            est = committed[agent]
            means.append(MeanCheck(name, agent, track.metric, est["mean"], value,
                                   (est["mean_ci"][0], est["mean_ci"][1]),
                                   sum(c.track == name and c.agent == agent for c in checks)))

    env = fingerprint_differences(manifest.get("environment"), environment_fingerprint()) if manifest else []
    return VerifyReport(str(folder), checks, means, env, notes, min_match)


def format_report(report: VerifyReport, verbose: bool = False) -> str:
    """The report as text: diverged episodes named, every mean against its interval, the environment."""
    lines = [f"verify {report.folder}: {len(report.episodes)} episodes re-scored"]
    for e in report.episodes:
        if e.verdict == "diverged" or verbose:
            extra = f" (max rel {e.max_rel:.1e})" if e.verdict == "last-digits" else ""
            lines.append(f"  {e.verdict:<11} {e.track} {e.agent} seed {e.seed} episode {e.episode}{extra}")
            for d in e.differences[:6]:
                lines.append(f"      {d}")
            if len(e.differences) > 6:
                lines.append(f"      ... {len(e.differences) - 6} more fields differ")
    lines.append("")
    lines.append("track means (sampled episodes re-scored) against the committed 95 % interval:")
    for m in report.means:
        lo, hi = m.interval
        lines.append(f"  {'inside ' if m.inside else 'OUTSIDE'} {m.track:<18} {m.agent:<20} {m.metric} "
                     f"{m.committed:.6g} -> {m.rescored:.6g}  [{lo:.6g}, {hi:.6g}]  ({m.sampled} re-scored)")
    lines.append("")
    if report.environment:
        lines.append("environment: differs from the leaderboard's manifest:")
        lines += [f"  {d}" for d in report.environment]
    else:
        lines.append("environment: the same stack and CPU as the leaderboard's manifest")
    for n in report.notes:
        lines.append(f"note: {n}")
    c = report.counts()
    lines.append("")
    lines.append(f"{c['exact']} exact, {c['last-digits']} last-digits, {c['diverged']} diverged: "
                 f"{100 * report.match_share:.1f} % within {RTOL:g} (needs >= {100 * report.min_match:.0f} %); "
                 f"{sum(m.inside for m in report.means)} of {len(report.means)} means inside their interval: "
                 + ("PASSED" if report.passed else "FAILED"))
    return "\n".join(lines)
