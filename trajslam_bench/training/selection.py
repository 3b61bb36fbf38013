"""``trajslam-bench select``: choose among trained runs on held-out seeds, never the test seeds.

A training run's own evaluations (``eval.csv``: 10 episodes every 2,000 decisions) move by
several points between neighbouring checkpoints, so a run's best evaluation is a noisy pick.
:func:`select` scores every candidate (the final ``model.zip`` of each run folder and, with
``best=True``, its ``best_model.zip``) beside reference agents (``frontier`` for the high
level, ``shortest-path`` for the low) on every track of the level, over protocol seeds that
are not test seeds (default 8, 9, 10, 11, 8 episodes each), and ranks them by one rule per
level (:data:`RULE`):

* high level: the highest mean over the tracks of each track's mean coverage (the mean of
  its per-seed means);
* low level: among the candidates that finished every episode and collided in at most 1 %
  of them (or no more often than the first reference), the lowest mean over the tracks of
  each track's mean landmark RMSE divided by the first reference's (``shortest-path``); the
  others rank after them.

A failed episode scores the metric's worst case, as on the leaderboard.

Each candidate is checked and copied as a learned baseline first
(:func:`~trajslam_bench.bench.register.register_checkpoint`, with the run's
``manifest.json``, so it plays with the grid view and action it was trained on and is never
unpickled) into ``OUT/candidates/``. The episodes go to a result store in ``OUT`` (an
interrupted or repeated selection resumes; an agent is keyed by its weights' hash), the
folder gets the leaderboard pages of the held-out seeds, and ``OUT/selection.json`` and
``OUT/selection.md`` hold the ranking: per candidate and track the mean, the per-seed means
and the seeds on which it is at or better than each reference.
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast
from collections.abc import Callable, Sequence

import numpy as np

from trajslam_bench.contract import Level
from trajslam_bench.io import atomic_write_text, git_commit, strict_json
from trajslam_bench.seeding import TEST_SEEDS

__all__ = ["Candidate", "Selection", "candidates_from", "select", "SELECTION_SEEDS", "SELECTION_EPISODES",
           "REFERENCES"]

SELECTION_SEEDS: tuple[int, ...] = (8, 9, 10, 11)
"""The default held-out protocol seeds (none is a test seed)."""
SELECTION_EPISODES = 8
"""The default episodes per seed."""
REFERENCES: dict[str, tuple[str, ...]] = {"high": ("frontier",), "low": ("shortest-path",)}
"""The default reference agents per level: the classic planner each learned agent must meet."""


@dataclass(frozen=True)
class Candidate:
    """One checkpoint to choose among.

    Attributes:
        name: its name in the tables (a word; also its baseline folder ``NAME-LEVEL``).
        checkpoint: the model's ``.zip``.
        training_manifest: the ``manifest.json`` of the run that wrote it, or ``None``.
    """

    name: str
    checkpoint: Path
    training_manifest: Path | None = None

    def level(self) -> Level | None:
        """The level its training manifest names (``None`` without one)."""
        if self.training_manifest is None:
            return None
        level = json.loads(self.training_manifest.read_text()).get("level")
        return level if level in ("high", "low") else None


def candidates_from(items: Sequence[str], best: bool = False) -> list[Candidate]:
    """Candidates from command-line items: ``PATH`` or ``NAME=PATH``.

    ``PATH`` is a run folder of ``trajslam-bench train`` (its ``model.zip``, and with
    ``best`` also its ``best_model.zip`` as ``NAME-best``) or a checkpoint ``.zip`` (with
    the ``manifest.json`` beside it, when that is a training manifest). Without ``NAME=``,
    the name is the run folder's name (``seed-3``), or the checkpoint's stem.

    Raises:
        FileNotFoundError: a path that does not exist, or a run folder without ``model.zip``.
        ValueError: two candidates with one name.
    """
    from trajslam_bench.bench.register import training_manifest_beside

    out: list[Candidate] = []
    for item in items:
        name, sep, path_s = item.partition("=")
        if not sep:
            name, path_s = "", item
        path = Path(path_s)
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such run folder or checkpoint")
        if path.is_dir():
            model = path / "model.zip"
            if not model.is_file():
                raise FileNotFoundError(f"{path}: no model.zip (`trajslam-bench train --out` writes it)")
            name = name or path.name
            out.append(Candidate(name, model, training_manifest_beside(model)))
            if best and (path / "best_model.zip").is_file():
                out.append(Candidate(f"{name}-best", path / "best_model.zip", training_manifest_beside(model)))
        else:
            out.append(Candidate(name or path.stem, path, training_manifest_beside(path)))
    names = [c.name for c in out]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"two candidates named {', '.join(twice)}; name them NAME=PATH")
    return out


@dataclass
class Selection:
    """The ranking of a selection (see the module docstring).

    Attributes:
        level: the level of every candidate.
        metric: the metric of the level's tracks.
        higher_is_better: its direction.
        seeds: the held-out protocol seeds.
        episodes: episodes per seed.
        tracks: the tracks, in order.
        scores: per agent (candidates and references): per track ``{"mean", "per_seed",
            "failed", "collided", "episodes"}``; over the tracks ``"mean"``,
            ``"failed_episodes"`` and ``"collision_rate"``; at the low level also ``"ratio"``
            (to the first reference) and ``"eligible"`` (within the rule's limits).
        candidates: the candidates' names, ranked (best first).
        references: the references' names.
        wins: per candidate, reference and track, the seeds on which the candidate's per-seed
            mean is at or above the reference's coverage (high level) or below its landmark
            RMSE (low level), as the learned agents' targets are written.
    """

    level: Level
    metric: str
    higher_is_better: bool
    seeds: list[int]
    episodes: int
    tracks: list[str]
    scores: dict[str, dict]
    candidates: list[str]
    references: list[str]
    wins: dict[str, dict[str, dict[str, int]]] = field(default_factory=dict)
    checkpoints: dict[str, str] = field(default_factory=dict)

    @property
    def chosen(self) -> str:
        """The best candidate by the rule."""
        return self.candidates[0]

    def table(self) -> str:
        """The ranking as a Markdown table: per-track means and the mean over the tracks."""
        digits = 1 if self.metric == "coverage" else 4
        low = self.level == "low"
        head = ["rank", "agent", *self.tracks, "mean", *([f"ratio to {self.references[0]}", "collisions"]
                                                          if low and self.references else [])]
        lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * (len(head) - 2)]
        ranked = [*self.candidates, *self.references]
        for i, name in enumerate(ranked):
            s = self.scores[name]
            cells = [f"{s[t]['mean']:.{digits}f}" + (f" ({s[t]['failed']} failed)" if s[t]["failed"] else "")
                     for t in self.tracks]
            cells.append(f"{s['mean']:.{digits}f}")
            if low and self.references:
                cells += [f"{s['ratio']:.3f}", f"{100 * s['collision_rate']:.1f} %"]
            rank = str(i + 1) if name in self.candidates else "ref."
            if name in self.candidates and low and not s.get("eligible", True):
                rank += " (over the collision limit)"
            lines.append(f"| {rank} | `{name}` | " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def wins_line(self, name: str) -> str:
        """On how many seeds of each track ``name`` is at or better than each reference."""
        parts = []
        for ref in self.references:
            per = ", ".join(f"{t} {self.wins[name][ref][t]}/{len(self.seeds)}" for t in self.tracks)
            parts.append(f"{'at or above' if self.higher_is_better else 'below'} `{ref}` on {per} seeds")
        return "; ".join(parts)

    def as_dict(self) -> dict:
        """Plain JSON: the protocol, the rule, the scores, the ranking and the chosen candidate."""
        return {"level": self.level, "metric": self.metric, "higher_is_better": self.higher_is_better,
                "rule": RULE[self.level], "heldout_seeds": self.seeds, "episodes_per_seed": self.episodes,
                "tracks": self.tracks, "ranking": self.candidates, "chosen": self.chosen,
                "references": self.references, "checkpoints": self.checkpoints, "scores": self.scores,
                "wins": self.wins}


COLLISION_LIMIT = 0.01
"""The low level's rule counts only candidates that collided in at most this share of their
episodes (or in no more than the first reference, where it collides more)."""

RULE = {"high": "the highest mean over the tracks of each track's mean held-out coverage (the mean of its "
                "per-seed means; a failed episode scores 0)",
        "low": "among the candidates that finished every episode and collided in at most 1 % of them (or no more "
               "often than the first reference), the lowest mean over the tracks of each track's mean held-out "
               "landmark RMSE divided by the first reference's (a failed episode scores the RMSE cap); the others "
               "rank after them"}


def _check_seeds(seeds: Sequence[int]) -> list[int]:
    """``seeds`` as ints, none a test seed (:meth:`Track.on_seeds` checks that they are distinct and >= 0)."""
    seeds = [int(s) for s in seeds]
    test = sorted(set(seeds) & set(TEST_SEEDS))
    if test:
        raise ValueError(f"seed(s) {', '.join(map(str, test))} are test seeds: choosing on them would fit the "
                         f"leaderboard; choose on other seeds (default {','.join(map(str, SELECTION_SEEDS))})")
    return seeds


def select(candidates: Sequence[Candidate], *, level: Level | None = None, tracks: Sequence[str] | None = None,
           seeds: Sequence[int] = SELECTION_SEEDS, episodes: int = SELECTION_EPISODES,
           references: Sequence[str] | None = None, out: str | Path = "selection", workers: int | None = None,
           progress: bool = True, pages: bool = True,
           on_registered: Callable[[Candidate, Path], None] | None = None) -> Selection:
    """Score ``candidates`` and ``references`` on held-out seeds and rank the candidates (module docstring).

    Args:
        candidates: the checkpoints (:func:`candidates_from`).
        level: their level (default: the one their training manifests name).
        tracks: the tracks (default: every built-in track of the level).
        seeds: held-out protocol seeds; none may be a test seed.
        episodes: episodes per seed.
        references: agents scored beside them (default :data:`REFERENCES`); any registered
            agent of the level, the shipped ``td3`` included.
        out: the selection's folder (its store makes a repeated selection resume).
        workers: worker processes (default: the CPUs available).
        progress: a progress bar.
        pages: write the leaderboard pages of the held-out seeds into ``out`` as well.
        on_registered: called with each candidate and its baseline manifest once it is checked.

    Raises:
        ValueError: no candidate, mixed or unknown levels, a test seed, a track of another
            level, a candidate named as a reference or a registered agent.
        CheckpointError: a checkpoint that is not a valid policy of the level (nothing is scored).
        KeyError: an unknown track or reference agent.
    """
    from trajslam_bench.bench.harness import evaluate, plan
    from trajslam_bench.bench.leaderboard import make_manifest, track_rows, write_leaderboard
    from trajslam_bench.bench.register import register_checkpoint
    from trajslam_bench.bench.store import ResultStore
    from trajslam_bench.bench.tracks import get_track, tracks as all_tracks
    from trajslam_bench.registry import agent_names, agent_spec, baseline_spec

    if not candidates:
        raise ValueError("select needs at least one candidate checkpoint")
    seeds = _check_seeds(seeds)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    levels: set[str] = {lv for c in candidates if (lv := c.level()) is not None}
    if level is None:
        if len(levels) != 1:
            raise ValueError("give the level (--level): " + ("the candidates' training manifests name "
                             f"{' and '.join(sorted(levels))}" if levels else "no candidate has a training manifest"))
        level = cast(Level, levels.pop())
    elif levels - {level}:
        raise ValueError(f"a candidate was trained at the {(levels - {level}).pop()} level, not the {level} level")
    if level not in ("high", "low"):
        raise ValueError(f"level must be 'high' or 'low', got {level!r}")
    refs = list(references if references is not None else REFERENCES[level])
    taken = set(agent_names(level))
    for c in candidates:
        if c.name in refs or c.name in taken:
            raise ValueError(f"candidate {c.name!r} has the name of a registered {level}-level agent; name it "
                             f"NAME=PATH")
    ref_specs = [agent_spec(level, r) for r in refs]
    track_list = [get_track(t) for t in tracks] if tracks is not None else [t for t in all_tracks() if t.level == level]
    wrong = [t.name for t in track_list if t.level != level]
    if wrong:
        raise ValueError(f"track(s) {', '.join(wrong)} are not {level}-level tracks")
    if not track_list:
        raise ValueError(f"no {level}-level track to score on")
    track_list = [t.shortened(episodes).on_seeds(seeds) for t in track_list]

    out = Path(out)
    specs = []
    checkpoints = {}
    for c in candidates:  # every checkpoint is checked before any episode runs
        manifest = register_checkpoint(c.name, level, c.checkpoint, out=out / "candidates", overwrite=True,
                                       training_manifest=c.training_manifest,
                                       description=f"selection candidate {c.name} ({c.checkpoint})")
        specs.append(baseline_spec(manifest))
        checkpoints[c.name] = str(c.checkpoint)
        if on_registered is not None:
            on_registered(c, manifest)
    specs += ref_specs
    store = ResultStore(out / ".cache" / "records.jsonl")
    records = evaluate(plan(track_list, specs), store, workers=workers, progress=progress)
    if pages:
        write_leaderboard(out, track_list, records, make_manifest(track_list, specs), pictures=False, specs=specs)

    scores: dict[str, dict] = {s.name: {} for s in specs}
    finished: dict[str, list] = {s.name: [] for s in specs}  # the episodes each agent finished, every track
    for track in track_list:
        for row in track_rows(track, [r for r in records if r.track == track.name], specs):
            scores[row.spec.name][track.name] = {
                "mean": float(row.estimate["mean"]), "per_seed": [float(v) for v in row.per_seed],
                "failed": row.failed, "collided": row.collision_rate, "episodes": len(row.records)}
            finished[row.spec.name] += [r for r in row.records if r.status == "ok"]
    names = [t.name for t in track_list]
    for name, entry in scores.items():
        entry["mean"] = float(np.mean([entry[t]["mean"] for t in names]))
        entry["failed_episodes"] = sum(entry[t]["failed"] for t in names)
        ok = finished[name]
        entry["collision_rate"] = float(np.mean([r.collided for r in ok])) if ok else float("nan")
    higher = track_list[0].higher_is_better
    if level == "low":
        first = scores[refs[0]] if refs else None
        limit = max(COLLISION_LIMIT, first["collision_rate"] if first else 0.0)
        for entry in scores.values():
            entry["ratio"] = (float(np.mean([entry[t]["mean"] / first[t]["mean"] for t in names]))
                              if first else entry["mean"])
            entry["eligible"] = bool(entry["failed_episodes"] == 0 and entry["collision_rate"] <= limit + 1e-12)

        def key(n: str) -> tuple:
            return (not scores[n]["eligible"], scores[n]["ratio"], n)
    else:
        def key(n: str) -> tuple:
            return (-scores[n]["mean"], n)
    ranked = sorted((c.name for c in candidates), key=key)
    wins: dict[str, dict[str, dict[str, int]]] = {}
    for n in ranked:
        wins[n] = {}
        for r in refs:
            wins[n][r] = {t: int(sum((a >= b) if higher else (a < b) for a, b in
                                     zip(scores[n][t]["per_seed"], scores[r][t]["per_seed"], strict=True)))
                          for t in names}
    selection = Selection(level, track_list[0].metric, higher, seeds, episodes, names, scores, ranked, refs, wins,
                          checkpoints)
    doc = selection.as_dict()
    doc.update(commit=git_commit(), written=_dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat())
    atomic_write_text(out / "selection.json", json.dumps(strict_json(doc), indent=1) + "\n")
    md = [f"# Selection among {len(ranked)} {level}-level candidate(s)", "",
          f"Held-out seeds {', '.join(map(str, seeds))} x {episodes} episodes (no test seed). Rule: {RULE[level]}.",
          "", selection.table(), "", f"Chosen: `{selection.chosen}` ({checkpoints[selection.chosen]}); "
          f"{selection.wins_line(selection.chosen)}.", ""]
    atomic_write_text(out / "selection.md", "\n".join(md))
    return selection
