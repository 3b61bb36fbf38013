"""Exploration efficiency: the records' distance, discoveries and progress, the AUC and ticks to 50 %, the pages."""

from __future__ import annotations

import gzip
import json
import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from trajslam_bench.agents import Agent
from trajslam_bench.bench import Track, efficiency, write_leaderboard
from trajslam_bench.bench.harness import EpisodeTask, evaluate, run_batch
from trajslam_bench.bench.leaderboard import RECORDS_JSON, load_records, track_rows
from trajslam_bench.bench.records import EpisodeRecord
from trajslam_bench.bench.runner import run_episode
from trajslam_bench.bench.store import ResultStore, _digest
from trajslam_bench.bench.tracks import get_track
from trajslam_bench.bench.verify import compare_records, verify_leaderboard
from trajslam_bench.envs.episode import Episode
from trajslam_bench.registry import AgentSpec, agent_spec

ROOT = Path(__file__).resolve().parents[1]
HIGH = Track("tiny-high", 1, "landmarks-15", "high", "shortest-path", ("coverage", "explored_share", "rmse_landmarks"),
             True, seeds=(12, 98), episodes=1, config={"n_trajectories": 6}, description="six decisions per episode")
LOW = Track("tiny-low-eff", 1, "wall-1", "low", "nearest-landmark", ("rmse_landmarks", "rmse_position"), False,
            seeds=(12, 98), episodes=1, config={"n_trajectories": 3}, description="three trajectories per episode")
EFFICIENCY_FIELDS = ("distance_m", "ticks_to_50", "ticks_to_90", "distance_to_50_m", "distance_to_90_m",
                     "discoveries", "progress")


class Crashes(Agent):
    """A high-level agent that raises on its second decision."""

    level = "high"

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.calls = 0

    def act(self, observation, context=None):
        self.calls += 1
        if self.calls >= 2:
            raise RuntimeError("gave up")
        return np.zeros(2)


CRASHES = AgentSpec("crashes", "high", Crashes, description="raises on its second decision")


def _run(track: Track, specs) -> dict[str, list[EpisodeRecord]]:
    tasks = [EpisodeTask(track, s, seed, 0) for s in specs for seed in track.seeds]
    out: dict[str, list[EpisodeRecord]] = {}
    for task, (_, record) in zip(tasks, run_batch(tasks), strict=True):
        out.setdefault(task.agent.name, []).append(record)
    return out


@pytest.fixture(scope="module")
def high_records() -> dict[str, list[EpisodeRecord]]:
    return _run(HIGH, [agent_spec("high", "random"), agent_spec("high", "nearest-landmark"), CRASHES])


def _old(record: EpisodeRecord) -> dict:
    """The record as a version without the efficiency fields wrote it."""
    return {k: v for k, v in record.as_dict().items() if k not in EFFICIENCY_FIELDS}


# ---------------------------------------------------------------------------- definitions (no episode)
def _synthetic(ticks, distances, counts, n=10, status="ok") -> EpisodeRecord:
    return EpisodeRecord(track="t", scenario="s", high="a", low="b", seed=1, episode=0, episode_seed=1,
                         landmarks=n, status=status,
                         discoveries={"tick": list(ticks), "distance_m": list(distances), "landmarks": list(counts)})


def test_auc_is_the_mean_of_the_coverage_step_function_over_d_max():
    # 10 % from 0 to 1 m, 30 % from 1 m to 3 m, 60 % after (held once the episode ended at 3 m)
    r = _synthetic([0, 10, 30], [0.0, 1.0, 3.0], [1, 3, 6])
    assert efficiency.coverage_auc(r, 4.0) == pytest.approx((10 * 1 + 30 * 2 + 60 * 1) / 4)
    assert efficiency.coverage_auc(r, 0.5) == pytest.approx(10.0)  # D_max before the first discovery
    grid = np.array([0.0, 0.99, 1.0, 2.5, 3.0, 9.0])
    assert efficiency.coverage_at(r, grid).tolist() == pytest.approx([10, 10, 30, 30, 60, 60])
    assert efficiency.coverage_at(r, np.array([0, 29, 30]), "tick").tolist() == pytest.approx([10, 30, 60])
    failed = _synthetic([], [], [], status="failed")
    assert math.isnan(efficiency.coverage_auc(failed, 4.0))
    assert efficiency.coverage_at(failed, grid).tolist() == [0.0] * len(grid)


def test_records_written_before_the_efficiency_fields_still_load():
    committed = load_records(ROOT / "leaderboard")[:20]
    assert all("discoveries" in r for r in committed)  # the committed leaderboard has them
    # a record as the suite wrote it before the fields existed
    raw = [{k: v for k, v in r.items() if k not in EFFICIENCY_FIELDS} for r in committed]
    for r in map(EpisodeRecord.from_dict, raw):
        assert not r.has_efficiency and math.isnan(r.distance_m) and r.ticks_to_50 is None
        track = get_track(r.track)
        assert math.isnan(efficiency.efficiency_score(r, "coverage_auc", track))
        json.dumps(r.as_dict(), allow_nan=False)


def test_verify_compares_the_efficiency_fields_when_both_records_have_them():
    new = _synthetic([0, 12], [0.0, 0.4], [2, 3]).as_dict()
    assert compare_records(new, json.loads(json.dumps(new)))[0] == "exact"
    edited = json.loads(json.dumps(new))
    edited["discoveries"]["distance_m"][1] = 0.2  # the same landmarks for less distance, by hand
    verdict, _, diffs = compare_records(edited, new)
    assert verdict == "diverged" and diffs[0].startswith("discoveries.distance_m[1]")
    old = {k: v for k, v in new.items() if k not in EFFICIENCY_FIELDS}
    assert compare_records(old, new)[0] == "exact"


# ---------------------------------------------------------------------------- real episodes
@pytest.mark.slow
def test_records_carry_consistent_efficiency_fields(high_records):
    finished = [r for name in ("random", "nearest-landmark") for r in high_records[name]]
    assert len(finished) == 4 and all(r.status == "ok" and r.has_efficiency for r in finished)
    for r in finished:
        d, p = r.discoveries, r.progress
        assert r.distance_m > 0 and json.dumps(r.as_dict(), allow_nan=False)
        # discoveries: tick 0 first, then strictly more landmarks, at non-decreasing ticks and distances
        assert d["tick"][0] == 0 and d["distance_m"][0] == 0.0
        assert np.all(np.diff(d["landmarks"]) > 0) and np.all(np.diff(d["tick"]) > 0)
        assert np.all(np.diff(d["distance_m"]) >= 0) and d["distance_m"][-1] <= r.distance_m
        assert 100 * d["landmarks"][-1] / r.landmarks == r.coverage
        # progress: one sample for tick 0 and one per trajectory, ending on the episode's final values
        assert len(p["tick"]) == r.trajectories + 1 and p["tick"][-1] == r.ticks
        assert np.all(np.diff(p["tick"]) > 0) and np.all(np.diff(p["distance_m"]) >= 0)
        assert np.all(np.diff(p["coverage"]) >= 0) and p["coverage"][-1] == r.coverage
        assert p["explored_share"][-1] == r.explored_share and p["distance_m"][-1] == r.distance_m
        assert p["rmse_landmarks"][0] is None
        per = [t["rmse_landmarks"] for t in r.per_trajectory]
        assert [math.nan if v is None else v for v in p["rmse_landmarks"][1:]] == pytest.approx(per, nan_ok=True)
        # the samples' coverage is the discoveries' step function at the samples' ticks
        r_cov = efficiency.coverage_at(r, np.array(p["tick"], float), "tick")
        assert r_cov.tolist() == pytest.approx(p["coverage"])
        # ticks to 50 % / 90 %: the first discovery entry at or above the threshold
        for percent in (50, 90):
            tick, dist = getattr(r, f"ticks_to_{percent}"), getattr(r, f"distance_to_{percent}_m")
            reached = [i for i, c in enumerate(d["landmarks"]) if 100 * c >= percent * r.landmarks]
            if reached:
                assert (tick, dist) == (d["tick"][reached[0]], d["distance_m"][reached[0]])
                assert reached[0] == 0 or 100 * d["landmarks"][reached[0] - 1] < percent * r.landmarks
            else:
                assert tick is None and dist is None and r.coverage < percent
        auc = efficiency.coverage_auc(r, efficiency.distance_budget(HIGH))
        assert 0 <= auc <= 100
        # the exact area against a fine Riemann sum of the same curve
        grid = np.linspace(0, efficiency.distance_budget(HIGH), 20001)
        assert auc == pytest.approx(efficiency.coverage_at(r, grid).mean(), abs=0.1)
    assert any(r.ticks_to_50 is not None for r in high_records["nearest-landmark"])


@pytest.mark.slow
def test_distance_is_the_simulated_base_path_and_an_observer_changes_nothing(high_records):
    episode = Episode(HIGH.episode_config())
    poses: list[np.ndarray] = []
    record = run_episode(episode, "random", "shortest-path", 12, 0, track=HIGH.name,
                         on_tick=lambda t: poses.append(np.array(t.pose_true[:2])))
    start = np.asarray(episode.world.arena.start_pose[:2], float)
    path = np.vstack([start, poses])
    assert record.distance_m == pytest.approx(float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))),
                                              rel=1e-12)
    # the same episode through the harness, with or without an observer: the same record, bit for bit
    stored = high_records["random"][0]
    assert compare_records(stored.as_dict(), record.as_dict())[0] == "exact"


@pytest.mark.slow
def test_failed_episodes_score_the_worst_case_and_pages_show_efficiency(high_records, tmp_path):
    failed = high_records["crashes"]
    assert all(r.status == "failed" and not r.has_efficiency for r in failed)
    budget = efficiency.tick_budget(HIGH)
    assert budget == 2 * 6 * 25 and efficiency.distance_budget(HIGH) == pytest.approx(3.0)
    for r in failed:
        assert efficiency.efficiency_score(r, "coverage_auc", HIGH) == 0.0
        assert efficiency.efficiency_score(r, "ticks_to_50", HIGH) == budget
    est = efficiency.efficiency_estimates(HIGH, high_records)
    assert est["coverage_auc"]["crashes"]["mean"] == 0.0 and est["ticks_to_50"]["crashes"]["mean"] == budget
    nearest = np.mean([efficiency.efficiency_score(r, "coverage_auc", HIGH) for r in high_records["nearest-landmark"]])
    assert est["coverage_auc"]["nearest-landmark"]["mean"] == pytest.approx(nearest)
    assert 0 < est["coverage_auc"]["random"]["mean"] <= 100

    records = [r for rs in high_records.values() for r in rs]
    specs = [agent_spec("high", "random"), agent_spec("high", "nearest-landmark"), CRASHES]
    write_leaderboard(tmp_path / "new", [HIGH], records, pictures=False, specs=specs)
    page = (tmp_path / "new" / "tiny-high.md").read_text()
    assert "coverage AUC (%) [95% CI]" in page and "ticks to 50 % [95% CI]" in page
    crash_row = next(line for line in page.splitlines() if "`crashes`" in line)
    assert f"| 0.0 [0.0, 0.0] | {budget} [{budget}, {budget}] |" in crash_row
    assert "![coverage curves](plots/tiny-high_coverage.png)" in page
    assert (tmp_path / "new" / "plots" / "tiny-high_coverage.png").stat().st_size > 1000
    header = (tmp_path / "new" / "records.csv").read_text().splitlines()[0].split(",")
    assert {"distance_m", "ticks_to_50", "distance_to_90_m"} <= set(header)

    # the same episodes as a version without the efficiency fields wrote them: "—", no curves
    old = [EpisodeRecord.from_dict(_old(r)) for r in records]
    write_leaderboard(tmp_path / "old", [HIGH], old, pictures=False, specs=specs)
    page = (tmp_path / "old" / "tiny-high.md").read_text()
    for name in ("random", "nearest-landmark"):
        row = next(line for line in page.splitlines() if f"`{name}`" in line)
        assert f"| {efficiency.MISSING} | {efficiency.MISSING} |" in row
    assert "coverage curves" not in page and not (tmp_path / "old" / "plots" / "tiny-high_coverage.png").exists()
    rows = track_rows(HIGH, old, specs)
    assert all(math.isnan(r.efficiency["coverage_auc"]["mean"]) for r in rows if r.spec.name != "crashes")


@pytest.mark.slow
def test_low_level_pages_plot_the_landmark_rmse_along_the_episode(tmp_path):
    records = _run(LOW, [agent_spec("low", "random"), agent_spec("low", "shortest-path")])
    flat = [r for rs in records.values() for r in rs]
    assert all(len(r.progress["tick"]) == r.trajectories + 1 for r in flat if r.status == "ok")
    write_leaderboard(tmp_path, [LOW], flat, pictures=False,
                      specs=[agent_spec("low", "random"), agent_spec("low", "shortest-path")])
    page = (tmp_path / "tiny-low-eff.md").read_text()
    assert "![landmark RMSE along the episode](plots/tiny-low-eff_rmse.png)" in page
    assert "coverage AUC" not in page  # the efficiency columns are the high-level tracks'
    assert (tmp_path / "plots" / "tiny-low-eff_rmse.png").stat().st_size > 1000


@pytest.mark.slow
def test_verify_rescoring_checks_new_fields_and_passes_old_records(tmp_path):
    track = replace(get_track("landmarks-15-high"), episodes=1)
    spec = agent_spec("high", "random")
    task = EpisodeTask(track, spec, 12, 0)
    (_, record), = run_batch([task])
    write_leaderboard(tmp_path, [track], [record], pictures=False, specs=[spec])
    rows = load_records(tmp_path)
    old = {k: v for k, v in rows[0].items() if k not in EFFICIENCY_FIELDS}
    (tmp_path / RECORDS_JSON).write_bytes(gzip.compress(json.dumps([old]).encode()))
    report = verify_leaderboard(tmp_path, sample=1, workers=1, progress=False)
    assert report.counts()["exact"] == 1 and report.passed
    edited = json.loads(json.dumps(rows[0]))
    edited["distance_m"] = edited["distance_m"] / 2  # the same coverage for half the distance, by hand
    (tmp_path / RECORDS_JSON).write_bytes(gzip.compress(json.dumps([edited]).encode()))
    report = verify_leaderboard(tmp_path, sample=1, workers=1, progress=False)
    assert report.counts()["diverged"] == 1 and not report.passed
    assert any(d.startswith("distance_m:") for d in report.episodes[0].differences)


@pytest.mark.slow
def test_a_store_of_records_without_efficiency_runs_those_episodes_again(tmp_path):
    path = tmp_path / "records.jsonl"
    tasks = [EpisodeTask(LOW, agent_spec("low", "shortest-path"), 12, 0)]
    (first,) = evaluate(tasks, ResultStore(path), workers=1, progress=False)
    row = json.loads(path.read_text())
    row["record"] = {k: v for k, v in row["record"].items() if k not in EFFICIENCY_FIELDS}
    row["sha256"] = _digest(row["key"], row["record"])  # a genuine line of an older version
    path.write_text(json.dumps(row) + "\n")
    with pytest.warns(RuntimeWarning, match="scored before records held the efficiency fields"):
        store = ResultStore(path)
    assert len(store) == 0
    with pytest.warns(RuntimeWarning, match="1 episode"):  # the writer reads the store again once it holds the lock
        (again,) = evaluate(tasks, store, workers=1, progress=False)
    assert again.has_efficiency and compare_records(first.as_dict(), again.as_dict())[0] == "exact"
    assert len(path.read_text().splitlines()) == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new line supersedes the old one: no conflict, no warning
        reread = ResultStore(path)
    assert len(reread) == 1 and reread.records()[0].has_efficiency
