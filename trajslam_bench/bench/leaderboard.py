"""The leaderboard: every registered agent on every track, scored and written to ``leaderboard/``.

``trajslam-bench leaderboard`` (and ``pytest --benchmark``) runs :func:`run_leaderboard`:

1. plans every episode (track x agent of its level x seed x episode) and scores the ones
   the result store does not hold yet (:mod:`trajslam_bench.bench.harness`);
2. writes, per track, a Markdown table (one row per agent, per-seed means as in the
   thesis's tables, the mean with a 95 % stratified-bootstrap interval, the IQM, the
   probability of improvement over ``random``, the other metrics, collision rate, failed
   episodes and their rate (a failed episode scores the metric's worst case:
   :mod:`trajslam_bench.bench.stats`), a mark on agents that read privileged ground truth), and a plot of the
   per-seed scores with their intervals; a picture of one episode per agent; the raw
   records as CSV and JSON; the run manifest; an index ``README.md``.

Everything in the folder is generated: the same code and records give the same files.
"""

from __future__ import annotations

import csv
import datetime as _dt
import gzip
import io
import json
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Iterable, Sequence

import numpy as np

from trajslam_bench.bench import efficiency, stats
from trajslam_bench.seeding import TEST_SEEDS
from trajslam_bench.bench.harness import BACKENDS, DECISION_TIMEOUT_S, contenders, evaluate, plan
from trajslam_bench.io import atomic_write_bytes, atomic_write_text, git_commit, strict_json
from trajslam_bench.bench.records import TIDY_COLUMNS, EpisodeRecord, RunManifest, tidy_row
from trajslam_bench.bench.store import ResultStore, episode_key
from trajslam_bench.bench.tracks import Track, get_track, tracks as all_tracks
from trajslam_bench.contract import Level
from trajslam_bench.registry import AgentSpec

__all__ = ["run_leaderboard", "write_leaderboard", "load_records", "store_records", "LEADERBOARD_DIR", "RECORDS_JSON",
           "track_rows", "METRIC_LABELS"]

LEADERBOARD_DIR = Path("leaderboard")
STORE_NAME = ".cache/records.jsonl"
RECORDS_JSON = "records.json.gz"
"""Every episode's full record (with its trajectories) as gzipped JSON; ``records.csv`` holds the
episode-level columns."""
REFERENCE = "random"

METRIC_LABELS = {
    "rmse_landmarks": ("landmark RMSE", "m"), "rmse_position": ("position RMSE", "m"),
    "rmse_orientation": ("orientation RMSE", "rad"), "coverage": ("coverage", "%"),
    "explored_share": ("explored share", ""),
}
_CSV_FIELDS = ["track", "scenario", "high", "low", "seed", "episode", "episode_seed", "status", "coverage",
               "rmse_position", "rmse_orientation", "rmse_landmarks", "trajectories", "collision_free", "collided",
               "aborted", "ticks", "landmarks", "landmarks_in_state", "map_accuracy", "explored_area_m2",
               "explored_share", "sum_trace_P", "distance_m", "ticks_to_50", "ticks_to_90", "distance_to_50_m",
               "distance_to_90_m", "wall_time_s", "error"]


def _fmt(v: float, metric: str) -> str:
    if v is None or not np.isfinite(v):
        return "-"
    return f"{v:.1f}" if metric == "coverage" else f"{v:.3f}" if metric == "explored_share" else f"{v:.4f}"


@dataclass
class _Row:
    spec: AgentSpec
    records: list
    per_seed: np.ndarray
    estimate: dict
    p_improve: float
    others: dict
    collision_rate: float
    failed: int
    filled: int
    efficiency: dict | None = None  # per efficiency metric its estimate (high-level tracks)


def track_rows(track: Track, records: Sequence[EpisodeRecord], specs: Sequence[AgentSpec]) -> list[_Row]:
    """The ranked rows of one track (best first) from its records."""
    by_agent: dict[str, list] = defaultdict(list)
    for r in records:
        by_agent[r.high if track.level == "high" else r.low].append(r)
    specs = [s for s in specs if s.name in by_agent]
    matrices, filled = {}, {}
    for s in specs:
        matrices[s.name], filled[s.name] = stats.score_matrix(by_agent[s.name], track.metric, track.seeds)
    estimates = stats.interval_estimates(matrices)
    ref = matrices.get(REFERENCE)
    eff = (efficiency.efficiency_estimates(track, {s.name: by_agent[s.name] for s in specs})
           if track.level == "high" else None)
    rows = []
    for s in specs:
        recs = by_agent[s.name]
        ok = [r for r in recs if r.status == "ok"]
        others = {m: float(np.nanmean([getattr(r, m) for r in ok])) if ok else float("nan") for m in track.metrics[1:]}
        # failed episodes count in the per-seed means as they do in the ranking (their worst case)
        per_seed = matrices[s.name].mean(axis=0)
        p = (float("nan") if ref is None or s.name == REFERENCE
             else stats.probability_of_improvement(matrices[s.name], ref, track.higher_is_better))
        rows.append(_Row(s, recs, per_seed, estimates[s.name], p, others,
                         float(np.mean([r.collided for r in ok])) if ok else float("nan"),
                         len(recs) - len(ok), filled[s.name],
                         {m: eff[m][s.name] for m in eff} if eff is not None else None))
    sign = -1.0 if track.higher_is_better else 1.0
    rows.sort(key=lambda r: (not np.isfinite(r.estimate["mean"]), sign * r.estimate["mean"]
                             if np.isfinite(r.estimate["mean"]) else 0.0, r.spec.name))
    return rows


def _table(track: Track, rows: list[_Row]) -> str:
    label, unit = METRIC_LABELS.get(track.metric, (track.metric, ""))
    unit_s = f" ({unit})" if unit else ""
    better = "higher" if track.higher_is_better else "lower"
    head = (["rank", "agent"] + [str(s) for s in track.seeds]
            + ["mean [95% CI]", "IQM", f"P(better than {REFERENCE})"]
            + [f"{METRIC_LABELS.get(m, (m, ''))[0]}" for m in track.metrics[1:]]
            + (list(efficiency.EFFICIENCY_HEADER) if track.level == "high" else []) + ["collisions", "failed (rate)"])
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * 2 + ["---:"] * (len(head) - 2)) + "|"]
    for i, r in enumerate(rows, 1):
        e = r.estimate
        mark = " \u2020" if r.spec.privileged else ""
        learned = " (learned)" if r.spec.learned else ""
        ci = (f"{_fmt(e['mean'], track.metric)} [{_fmt(e['mean_ci'][0], track.metric)}, "
              f"{_fmt(e['mean_ci'][1], track.metric)}]")
        cells = ([str(i), f"`{r.spec.name}`{mark}{learned}"] + [_fmt(v, track.metric) for v in r.per_seed]
                 + [ci, _fmt(e["iqm"], track.metric), "-" if not np.isfinite(r.p_improve) else f"{r.p_improve:.2f}"]
                 + [_fmt(r.others[m], m) for m in track.metrics[1:]]
                 + ([efficiency.format_estimate(r.efficiency[m], m) for m in efficiency.EFFICIENCY_METRICS]
                    if track.level == "high" and r.efficiency is not None else [])
                 + [f"{100 * r.collision_rate:.0f} %" if np.isfinite(r.collision_rate) else "-",
                    f"{r.failed} ({100 * r.failed / max(1, len(r.records)):.0f} %)"])
        lines.append("| " + " | ".join(cells) + " |")
    n_eps = max((len(r.records) for r in rows), default=0)
    notes = [
        f"Ranked by **{label}**{unit_s}, {better} is better: per-seed columns are the mean over that seed's "
        f"episodes; *mean* is the mean of the per-seed means with its 95 % stratified-bootstrap interval "
        f"(episodes resampled within each seed), *IQM* the interquartile mean over all episodes "
        f"(rliable). *P(better than {REFERENCE})*: the chance an episode beats one of `{REFERENCE}` on the same "
        f"seed. Other metrics are means over episodes. *collisions*: share of episodes that ended on one.",
        f"{len(track.seeds)} seeds x {track.episodes} episodes ({n_eps} per agent in these records).",
    ]
    if track.level == "high":
        notes.append(efficiency.table_note(track))
    if any(r.spec.privileged for r in rows):
        notes.append("\u2020 reads privileged ground truth (the true landmark positions); no real robot has it.")
    worst = _fmt(stats.worst_score(track.metric), track.metric)
    notes.append(f"*failed (rate)*: episodes the agent did not finish (it raised or exited, its process died, "
                 f"a decision ran over the time limit, or it returned a bad action). A failed episode scores the "
                 f"worst case, {worst}{unit_s}, in the per-seed columns, the mean and the IQM; the other metrics "
                 f"are over finished episodes.")
    if any(r.filled - r.failed for r in rows):
        notes.append(f"Undefined values (an episode with no completed tick) also score {worst}: "
                     + ", ".join(f"`{r.spec.name}` {r.filled - r.failed}" for r in rows if r.filled - r.failed)
                     + ".")
    return "\n".join(lines) + "\n\n" + "\n".join(f"{n}" if i == 0 else f"\n{n}" for i, n in enumerate(notes)) + "\n"


def _plot(track: Track, rows: list[_Row], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    label, unit = METRIC_LABELS.get(track.metric, (track.metric, ""))
    fig, ax = plt.subplots(figsize=(7.5, 3.6), dpi=110)
    n = max(len(rows), 1)
    x = np.arange(len(track.seeds))
    for i, r in enumerate(rows):
        m, _ = stats.score_matrix(r.records, track.metric, track.seeds)
        iv = stats.per_seed_intervals(m)
        off = (i - (n - 1) / 2) * 0.8 / n
        err = np.vstack((iv[:, 0] - iv[:, 1], iv[:, 2] - iv[:, 0]))
        ax.errorbar(x + off, iv[:, 0], yerr=np.nan_to_num(err), fmt="o", capsize=3,
                    label=r.spec.name + (" \u2020" if r.spec.privileged else ""))
    ax.set_xticks(x, [str(s) for s in track.seeds])
    ax.set_xlabel("test seed")
    ax.set_ylabel(f"{label} ({unit})" if unit else label)
    ax.set_title(f"{track.name} v{track.version}: mean per seed, 95 % bootstrap interval", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def _efficiency_plot(track: Track, rows: list[_Row], folder: Path) -> Path | None:
    """Coverage curves (high-level tracks) or the landmark RMSE along the episode (low-level); the path, if drawn."""
    agents = {r.spec.name: r.records for r in rows}
    labels = {r.spec.name: r.spec.name + (" \u2020" if r.spec.privileged else "") for r in rows}
    if track.level == "high":
        path = folder / f"{track.name}_coverage.png"
        drawn = efficiency.plot_coverage_curves(track, agents, path, labels)
    else:
        path = folder / f"{track.name}_rmse.png"
        drawn = efficiency.plot_rmse_along(track, agents, path, labels)
    return path if drawn else None


def _episode_picture(track: Track, spec: AgentSpec, path: Path) -> None:
    """The last frame of episode 0 of the track's first seed, with this agent run as it is scored."""
    from trajslam_bench.bench.worker import EpisodeTask, episode_picture

    episode_picture(EpisodeTask(track, spec, track.seeds[0], 0), path)


def write_leaderboard(out: str | Path, tracks: Sequence[Track], records: Sequence[EpisodeRecord],
                      manifest: RunManifest | None = None, pictures: bool = True,
                      specs: Sequence[AgentSpec] | None = None) -> list[Path]:
    """Write the leaderboard files for ``records``; the paths written."""
    out = Path(out)
    specs = list(specs if specs is not None else contenders())
    written = []
    over = _seeds_phrase(sorted({s for t in tracks for s in t.seeds}))
    index = ["# Leaderboard", "", "Generated by `trajslam-bench leaderboard` (do not edit by hand). Each track "
             f"scores the agents of one level with a fixed partner at the other level over {over}; "
             "see the track pages for the tables, and `records.csv` / `records.json.gz` for every episode.", ""]
    index += ["| track | level | scenario | partner | ranked by | best | thesis |", "|---|---|---|---|---|---|---|"]
    for track in tracks:
        recs = [r for r in records if r.track == track.name]
        level_specs = [s for s in specs if s.level == track.level]
        rows = track_rows(track, recs, level_specs)
        label, unit = METRIC_LABELS.get(track.metric, (track.metric, ""))
        page = [f"# {track.name} (v{track.version})", "", f"{track.description}. Scenario `{track.scenario_name}`; the "
                f"agent plays the **{track.level}** level, the partner `{track.partner}` the {track.partner_level} "
                f"level." + (f" Thesis: {track.thesis}." if track.thesis else ""), "",
                _table(track, rows), f"![per-seed scores](plots/{track.name}.png)", ""]
        extra = _efficiency_plot(track, rows, out / "plots") if rows else None
        if extra is not None:
            written.append(extra)
            what = "coverage curves" if track.level == "high" else "landmark RMSE along the episode"
            page += [f"![{what}](plots/{extra.name})", ""]
        if pictures:
            page.append(f"One episode (seed {track.seeds[0]:d}, episode 0) of each agent, last frame:")
            page.append("")
            for r in rows:
                pic = out / "episodes" / f"{track.name}_{r.spec.name}.png"
                try:
                    _episode_picture(track, r.spec, pic)
                    written.append(pic)
                    page.append(f"`{r.spec.name}`: ![{r.spec.name}](episodes/{pic.name})")
                except Exception as exc:  # a picture is a courtesy; a failing agent shows in the table
                    page.append(f"`{r.spec.name}`: no picture ({type(exc).__name__}: {exc})")
                page.append("")
        atomic_write_text(out / f"{track.name}.md", "\n".join(page))
        written.append(out / f"{track.name}.md")
        if rows:
            _plot(track, rows, out / "plots" / f"{track.name}.png")
            written.append(out / "plots" / f"{track.name}.png")
        best = f"`{rows[0].spec.name}` {_fmt(rows[0].estimate['mean'], track.metric)}" if rows else "-"
        index.append(f"| [{track.name}]({track.name}.md) | {track.level} | `{track.scenario_name}` "
                     f"| `{track.partner}` | "
                     f"{label}{f' ({unit})' if unit else ''}, {'higher' if track.higher_is_better else 'lower'} "
                     f"better | {best} | {track.thesis or '-'} |")
    atomic_write_text(out / "README.md", "\n".join(index) + "\n")
    written.append(out / "README.md")
    rows_json = [r.as_dict() for r in records]
    # gzip with a fixed timestamp, so the same records give the same bytes; the per-trajectory
    # details make the plain JSON of a full leaderboard tens of megabytes
    body = (json.dumps(rows_json, indent=0, allow_nan=False) + "\n").encode("utf-8")
    atomic_write_bytes(out / RECORDS_JSON, gzip.compress(body, mtime=0))
    table = io.StringIO(newline="")
    fields = [*TIDY_COLUMNS, *_CSV_FIELDS]
    w = csv.DictWriter(table, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    levels = {t.name: t.level for t in tracks}
    for entry in rows_json:
        row = tidy_row(entry, levels[entry["track"]]) if entry.get("track") in levels else entry
        w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in fields})
    atomic_write_text(out / "records.csv", table.getvalue())
    written += [out / RECORDS_JSON, out / "records.csv"]
    if manifest is not None:
        atomic_write_text(out / "manifest.json", json.dumps(manifest.as_dict(), indent=1, allow_nan=False) + "\n")
        written.append(out / "manifest.json")
    return written


def load_records(folder: str | Path) -> list[dict]:
    """The records a leaderboard folder holds (``records.json.gz``), one dict per episode."""
    return json.loads(gzip.decompress((Path(folder) / RECORDS_JSON).read_bytes()))


def store_records(folder: str | Path, store: ResultStore) -> int:
    """Put a leaderboard folder's committed episodes into ``store``, keyed as they were scored.

    Each record of ``records.json.gz`` gets the key of the track version and the agent
    version and source that the folder's ``manifest.json`` says scored it, so a run over
    the store re-scores exactly the episodes whose track or agent changed since (another
    version, other weights) and the ones it never held. Keys the store holds already keep
    their record.

    Returns:
        How many records were added.

    Raises:
        FileNotFoundError: ``folder`` has no ``records.json.gz`` or ``manifest.json``.
        ValueError: a record names a track or agent its manifest does not list.
    """
    folder = Path(folder)
    for name in (RECORDS_JSON, "manifest.json"):
        if not (folder / name).is_file():
            raise FileNotFoundError(f"{folder / name}: no such file; --from-records needs a leaderboard folder that "
                                    f"trajslam-bench leaderboard wrote")
    manifest = json.loads((folder / "manifest.json").read_text())
    versions = {t["name"]: (int(t["version"]), t["level"]) for t in manifest["tracks"]}
    agents = {(a["level"], a["name"]): a for a in manifest["agents"]}
    new = []
    for row in load_records(folder):
        if row["track"] not in versions:
            raise ValueError(f"{folder}: a record of track {row['track']!r}, which its manifest does not list")
        version, level = versions[row["track"]]
        agent = agents.get((level, row[level]))
        if agent is None:
            raise ValueError(f"{folder}: a record of the {level}-level agent {row[level]!r}, which its manifest "
                             f"does not list")
        key = episode_key(row["track"], version, level, agent["name"], agent["version"], row["seed"], row["episode"],
                          agent["source"])
        if key not in store:
            new.append((key, EpisodeRecord.from_dict(row)))
    if new:
        store.add_many(new)
    return len(new)


def make_manifest(tracks: Sequence[Track], specs: Sequence[AgentSpec]) -> RunManifest:
    """The run manifest of scoring ``specs`` on ``tracks``."""
    from dataclasses import asdict

    import trajslam_bench
    from trajslam_bench.envs.observations import observation_fingerprint
    from trajslam_bench.fingerprint import environment_fingerprint

    # an arena file's track holds its Scenario object: the manifest names it
    configs = {t.name: strict_json({**asdict(t.episode_config()), "scenario": t.scenario_name}) for t in tracks}
    prints = {}
    for t in tracks:
        prints[t.level] = observation_fingerprint(t.level, t.episode_config())
    return RunManifest(tracks=[t.as_dict() for t in tracks], agents=[_portable(s.as_dict()) for s in specs],
                       episode_config=configs, observation_fingerprint=prints,
                       package_version=trajslam_bench.__version__, git_commit=git_commit(),
                       created=_dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
                       environment=environment_fingerprint())


def _portable(agent: dict) -> dict:
    """An agent's metadata with the shipped baselines' paths relative to the installed package
    (``trajslam_bench/baselines/td3-high``): the committed manifest names no machine's folders.
    Other paths (a user's baselines) stay as they are."""
    import os

    import trajslam_bench

    # absolute, not resolved: the package's baselines folder may be a link to the checkout's
    root = Path(os.path.abspath(Path(trajslam_bench.__file__).parent))

    def relative(path: str) -> str:
        try:
            return (Path("trajslam_bench") / Path(os.path.abspath(path)).relative_to(root)).as_posix()
        except ValueError:
            return path

    out = dict(agent)
    if isinstance(out.get("weights"), str):
        out["weights"] = relative(out["weights"])
    source = out.get("source")
    if isinstance(source, str) and source.startswith("baseline "):
        out["source"] = "baseline " + relative(source[len("baseline "):])
    return out


def _seeds_phrase(seeds: Sequence[int]) -> str:
    """How the index names the run's seeds: the test seeds, held-out ones, or some of each."""
    if set(seeds) == set(TEST_SEEDS):
        return "the test seeds"
    listed = ", ".join(str(s) for s in seeds)
    if set(seeds).isdisjoint(TEST_SEEDS):
        return f"the held-out seeds {listed} (none of them a test seed)"
    return f"the seeds {listed}"


def run_leaderboard(track_names: Iterable[str] | None = None, agent_names: Iterable[str] | None = None,
                    episodes: int | None = None, out: str | Path = LEADERBOARD_DIR, workers: int | None = None,
                    resume: bool = True, pictures: bool = True, progress: bool = True, backend: str = "local",
                    ray_address: str | None = None, decision_timeout: float | None = DECISION_TIMEOUT_S,
                    episode_timeout: float | None = None, seeds: Sequence[int] | None = None,
                    from_records: str | Path | None = None) -> list[EpisodeRecord]:
    """Score agents on tracks and write the leaderboard (see the module docstring).

    Args:
        track_names: tracks (default all).
        agent_names: agents by name (default every registered agent of each track's level).
        episodes: episodes per seed (default each track's 20).
        out: the leaderboard folder.
        workers: worker processes (default both cores).
        resume: reuse the episodes already in the folder's store (``.cache/records.jsonl``).
        pictures: draw one episode per agent and track.
        backend: ``"local"`` (a process pool) or ``"ray"`` (Ray tasks, on a local Ray
            instance or the cluster at ``ray_address`` / ``$RAY_ADDRESS``); the same records.
        decision_timeout, episode_timeout: time limits of one call into an agent and of one
            episode (:func:`~trajslam_bench.bench.harness.evaluate`).
        seeds: protocol seeds instead of each track's five test seeds (:meth:`Track.on_seeds`);
            the pages' per-seed columns follow them. Seeds other than the test seeds make a
            held-out check, for choosing among trained agents without looking at the test.
        from_records: a leaderboard folder (the committed ``leaderboard/``) whose episodes
            are put into the store first (:func:`store_records`), so only what changed since
            it was scored runs.

    Raises:
        KeyError: an unknown track or agent name.
        ValueError: seeds that are not distinct and >= 0.
        ImportError: ``backend="ray"`` without Ray installed (before any episode runs).
        StoreLocked: another run is writing to ``out`` (before any episode runs).
        StoreError: the folder's store holds two different records of one episode.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; one of {', '.join(BACKENDS)}")
    if backend == "ray":
        from trajslam_bench.bench.ray_backend import import_ray

        import_ray()
    tracks = [get_track(n) for n in (track_names or [t.name for t in all_tracks()])]
    if episodes is not None:
        tracks = [t.shortened(episodes) for t in tracks]
    if seeds is not None:
        tracks = [t.on_seeds(seeds) for t in tracks]
    if agent_names is not None:
        agent_names = list(agent_names)
        levels = {t.level for t in tracks}
        for name in agent_names:
            if not any(_known(lv, name) for lv in levels):
                known = sorted({s.name for s in contenders() if s.level in levels})
                raise KeyError(f"unknown agent {name!r} for the tracks' levels; known: {', '.join(known)}")
        specs = [s for s in contenders() if s.name in agent_names and s.level in levels]
    else:
        specs = [s for s in contenders() if s.level in {t.level for t in tracks}]
    out = Path(out)
    store_path = out / STORE_NAME
    store = ResultStore(store_path, fresh=not resume)
    if from_records is not None:
        try:
            store_records(from_records, store)
        finally:
            store.release()  # evaluate() takes the lock again
    tasks = plan(tracks, specs)
    records = evaluate(tasks, store, workers=workers, progress=progress, backend=backend, ray_address=ray_address,
                       decision_timeout=decision_timeout, episode_timeout=episode_timeout)
    write_leaderboard(out, tracks, records, make_manifest(tracks, specs), pictures=pictures, specs=specs)
    return records


def _known(level: Level, name: str) -> bool:
    return any(s.level == level and s.name == name for s in contenders())
