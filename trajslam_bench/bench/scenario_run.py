"""``trajslam-bench run``: any agent pair on any scenario, with a table, JSON, traces and a video.

:func:`run_scenario` checks every output before the first episode, runs the protocol
(episode ``k`` of each seed, :mod:`trajslam_bench.seeding`), writes the JSON after every
episode (so an interrupted run keeps what it did) and returns the records. A
``KeyboardInterrupt`` becomes :class:`RunInterrupted` (a ``KeyboardInterrupt`` too) after the
last finished episode is saved; it holds the records so far.

By default the episodes run one after the other in this process (traces and renders need
that). ``backend="ray"`` scores them through the benchmark harness as Ray tasks instead
(:mod:`trajslam_bench.bench.ray_backend`), with the same records; an agent that raises
there is a ``"failed"`` episode instead of an error.
"""

from __future__ import annotations

import json
from dataclasses import asdict, fields, replace
from pathlib import Path
from collections.abc import Sequence

import numpy as np

from trajslam_bench.bench.harness import BACKENDS, EpisodeTask, evaluate
from trajslam_bench.io import atomic_write_text, check_output, check_output_dir, strict_json
from trajslam_bench.bench.records import TIDY_COLUMNS, EpisodeRecord, columns, tidy_row, trajectory_rows
from trajslam_bench.bench.runner import run_protocol
from trajslam_bench.bench.tracks import one_off_track
from trajslam_bench.contract import PRESCRIBED, Level
from trajslam_bench.envs.episode import Episode, EpisodeConfig
from trajslam_bench.fingerprint import environment_fingerprint
from trajslam_bench.registry import agent_spec

__all__ = ["run_scenario", "summary_table", "run_json_paths", "RunInterrupted", "TABLE_LEGEND", "RUN_JSON_NOTE",
           "RUN_JSON_LAYOUT"]

TABLE_LEGEND = (
    "coverage: % of the arena's landmarks observed; pos / orient / lmk: RMSE of the robot position (m), its\n"
    "orientation (rad) and the mapped landmarks (m), per tick averaged over each trajectory, then over the\n"
    "trajectories; coll-free / traj: collision-free and total trajectories per episode; collided: episodes\n"
    "that ended on a collision. Rows: means over each seed's episodes; 'all': over every episode.")

RUN_JSON_NOTE = ("Strict JSON: a metric that is undefined for an episode (an RMSE with no completed tick, a landmark "
                 "RMSE before any landmark was mapped) is null.")

RUN_JSON_LAYOUT = """The files of ``run --json PATH`` (all strict JSON; undefined metrics are ``null``):

* ``PATH``: one column per key, one entry per episode (pandas' ``orient="list"``), so
  ``pandas.read_json(PATH)`` is one tidy row per episode: ``agent``, ``partner``, ``level``
  (the agent under test, its partner at the other level, that level), ``high``, ``low``,
  ``scenario``, ``seed``, ``episode``, ``episode_seed``, the metrics, ``status``, ``error``;
  its ``episodes`` column holds each episode's full record as the earlier layout had it
  (``json.load(f)["episodes"]``: a list of dicts with ``collided``, ``coverage``,
  ``rmse_landmarks``, ``rmse_position``, ..., ``per_trajectory``, ``timings_s`` and the
  efficiency series ``discoveries`` and ``progress``, see :mod:`trajslam_bench.bench.records`);
* ``PATH`` with ``.run.json`` for ``.json``: the run itself (``scenario``,
  ``scenario_version``, ``high``, ``low``, ``level``, ``seeds``, ``episodes_per_seed``, the
  whole ``config``);
* ``PATH`` with ``.trajectories.json``: a list of rows, one per trajectory
  (:func:`~trajslam_bench.bench.records.trajectory_rows`), ``pandas.read_json`` reads it too.
"""


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C; :attr:`records` are its finished episodes (saved already)."""

    def __init__(self, records: Sequence[EpisodeRecord]) -> None:
        super().__init__(f"interrupted after {len(records)} finished episode(s)")
        self.records: list[EpisodeRecord] = list(records)


def run_json_paths(json_path: str | Path) -> tuple[Path, Path, Path]:
    """The three files of ``run --json PATH``: the episodes, the run, the trajectories."""
    path = Path(json_path)
    stem = path.with_suffix("")
    return path, stem.with_name(stem.name + ".run.json"), stem.with_name(stem.name + ".trajectories.json")


def summary_table(records: Sequence[EpisodeRecord]) -> str:
    """Per-seed and overall means of the headline metrics, as fixed-width text."""
    keys = [("coverage", "coverage %", "{:.1f}"), ("rmse_position", "pos m", "{:.4f}"),
            ("rmse_orientation", "orient rad", "{:.4f}"), ("rmse_landmarks", "lmk m", "{:.4f}"),
            ("collision_free", "coll-free", "{:.1f}"), ("trajectories", "traj", "{:.1f}")]
    header = f"{'seed':>6} {'eps':>4} " + " ".join(f"{label:>11}" for _, label, _ in keys) + f" {'collided':>9}"
    lines = [header, "-" * len(header)]
    groups: dict = {}
    for r in records:
        groups.setdefault(r.seed, []).append(r)
    groups["all"] = list(records)
    for seed, rows in groups.items():
        cells = []
        for key, _, fmt in keys:
            vals = np.array([getattr(r, key) for r in rows], float)
            vals = vals[np.isfinite(vals)]
            cells.append(f"{fmt.format(vals.mean()) if vals.size else '-':>11}")
        collided = sum(bool(r.collided) for r in rows)
        lines.append(f"{seed!s:>6} {len(rows):>4} " + " ".join(cells) + f" {collided:>9}")
    return "\n".join(lines)


def _check_render(path: str) -> None:
    check_output(path, "--render", (".gif", ".mp4", ".png"))
    if Path(path).suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ValueError("--render .mp4 needs imageio-ffmpeg (pip install 'trajslam-bench[video]'); "
                             "or use .gif") from None


def run_scenario(config: EpisodeConfig, high: str | None, low: str, seeds: Sequence[int], episodes: int,
                 json_path: str | None = None, trace_dir: str | None = None, render: str | None = None,
                 progress: bool = True, backend: str = "local", ray_address: str | None = None,
                 level: str = "low") -> tuple[list[EpisodeRecord], str]:
    """Run ``episodes`` episodes per seed of the pair ``(high, low)``; the records and the high-level name used.

    Args:
        config: the episode settings (its scenario is the one run).
        high: high-level agent name, ``"fixed"``, or ``None`` (``fixed`` where the scenario
            prescribes sensing locations, else ``frontier``).
        low: low-level agent name.
        seeds: protocol seeds (non-negative, distinct).
        episodes: episodes per seed.
        json_path, trace_dir, render: optional outputs (checked before anything runs).
        backend: ``"local"`` (this process) or ``"ray"`` (Ray tasks through the harness;
            no traces or renders).
        ray_address: the Ray cluster (default ``$RAY_ADDRESS``, else a local Ray instance).
        level: the level under test: its agent is the JSON's ``agent``, the other one the
            ``partner`` (see :data:`RUN_JSON_LAYOUT`).

    Raises:
        RunInterrupted: Ctrl-C; it holds the episodes finished (and saved) before it.
        KeyError: unknown agent; ValueError: bad seeds, ``fixed`` on a scenario without
        sensing sites, an output that cannot be written, or traces or a render asked of
        the Ray backend; ImportError: ``backend="ray"`` without Ray installed.
    """
    from tqdm import tqdm

    from trajslam_bench.world.scenarios import get_scenario

    scenario = config.scenario if not isinstance(config.scenario, str) else get_scenario(config.scenario)
    high = high or (PRESCRIBED if scenario.has_fixed_locations else "frontier")
    if high == PRESCRIBED and not scenario.has_fixed_locations:
        raise ValueError(f"--high {PRESCRIBED}: scenario {scenario.name!r} has no sensing sites; choose a high-level "
                         f"agent")
    agent_spec("high", high)
    agent_spec("low", low)
    if level not in ("high", "low"):
        raise ValueError(f"--level must be 'high' or 'low', got {level!r}")
    if json_path is not None:
        for path in run_json_paths(json_path):
            check_output(str(path), "--json", (".json",))
    if trace_dir is not None:
        check_output_dir(trace_dir, "--trace")
    if render is not None:
        _check_render(render)
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; one of {', '.join(BACKENDS)}")
    if backend != "local":
        for option, value in (("--trace", trace_dir), ("--render", render)):
            if value is not None:
                raise ValueError(f"{option} needs the local backend (the episode runs in this process)")
        from trajslam_bench.bench.ray_backend import import_ray

        import_ray()

    payload = {"scenario": scenario.name, "scenario_version": scenario.version, "high": high, "low": low,
               "level": level, "seeds": list(seeds), "episodes_per_seed": episodes,
               "config": strict_json(asdict(config)), "note": RUN_JSON_NOTE, "environment": environment_fingerprint()}
    payload["config"]["scenario"] = scenario.name
    if json_path is not None:
        json_files = run_json_paths(json_path)
        atomic_write_text(json_files[1], json.dumps(payload, indent=1, allow_nan=False))

    def save(done: Sequence[EpisodeRecord]) -> None:
        if json_path is not None:
            rows = [r.as_dict() for r in done]
            table = columns([tidy_row(r, level) for r in rows], TIDY_COLUMNS)
            # every top-level value is one entry per episode, which is what pandas.read_json reads
            table["episodes"] = rows
            atomic_write_text(json_files[0], json.dumps(table, indent=1, allow_nan=False))
            atomic_write_text(json_files[2], json.dumps([t for r in rows for t in trajectory_rows(r, level)],
                                                        indent=1, allow_nan=False))

    if backend != "local":
        return _run_harness(config, scenario, high, low, seeds, episodes, save, progress, backend, ray_address,
                            level), high

    if trace_dir is not None:
        Path(trace_dir).mkdir(parents=True, exist_ok=True)
    episode = Episode(config, record_trace=trace_dir is not None)
    video = None
    records: list[EpisodeRecord] = []

    def start(seed: int, k: int):
        nonlocal video
        if render is None or video is not None:
            return None  # only the first episode is animated
        from trajslam_bench.render.episode_video import EpisodeVideo

        video = EpisodeVideo(episode, last_only=Path(render).suffix.lower() == ".png")
        return video.on_tick

    def end(record: EpisodeRecord, ep: Episode) -> None:
        records.append(record)
        if trace_dir is not None:
            ep.save_trace(Path(trace_dir) / f"{scenario.name}_seed{record.seed}_ep{record.episode}.npz")
        if video is not None and render is not None and len(records) == 1:  # a video is made for render only
            video.save(render)
        bar.set_postfix(coverage=f"{record.coverage:.0f}%", rmse=f"{record.rmse_position:.3f}")
        bar.update(1)
        save(records)

    bar = tqdm(total=len(seeds) * episodes, desc=f"{scenario.name} {high}/{low}", unit="ep", disable=not progress)
    try:
        run_protocol(episode, high, low, seeds, episodes, on_episode_start=start, on_episode_end=end)
    except KeyboardInterrupt as exc:
        raise RunInterrupted(records) from exc
    finally:
        bar.close()
    return records, high


def _run_harness(config: EpisodeConfig, scenario, high: str, low: str, seeds: Sequence[int], episodes: int, save,
                 progress: bool, backend: str, ray_address: str | None, level: str = "low") -> list[EpisodeRecord]:
    """The pair's episodes through the harness: the agent under test on a one-off track of its level.

    The harness isolates the agent under test (not the partner), so the track is of the
    level under test: a high-level agent in front of ``low``, or the low-level one behind ``high``.
    """
    settings = {f.name: getattr(config, f.name) for f in fields(config) if f.name != "scenario"}
    # an agent that plays only as a partner (``fixed``) leaves the low level under test
    under_test: Level = "high" if level == "high" and not agent_spec("high", high).partner_only else "low"
    agent, partner = (high, low) if under_test == "high" else (low, high)
    track = one_off_track(config.scenario, under_test, partner, seeds=tuple(seeds), episodes=episodes, config=settings)
    spec = agent_spec(under_test, agent)
    tasks = [EpisodeTask(track, spec, int(s), k) for s in seeds for k in range(episodes)]
    done: list[EpisodeRecord] = []

    def arrived(key: str, record: EpisodeRecord) -> None:
        done.append(_as_run_record(record, scenario.name))
        save(done)

    try:
        records = evaluate(tasks, None, progress=progress, on_record=arrived, backend=backend,
                           ray_address=ray_address)
    except KeyboardInterrupt as exc:
        raise RunInterrupted(done) from exc
    records = [_as_run_record(r, scenario.name) for r in records]
    save(records)  # in the protocol's order
    return records


def _as_run_record(record: EpisodeRecord, scenario: str) -> EpisodeRecord:
    # a run scores a pair, not a track: its records are the ones the local loop writes
    return replace(record, track=None, scenario=record.scenario if record.status == "ok" else scenario)
