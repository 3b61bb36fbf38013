"""``trajslam-bench select``: real tiny TD3 runs ranked on held-out seeds beside frontier."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from trajslam_bench.agents.sb3_policy import CheckpointError
from trajslam_bench.cli import main
from trajslam_bench.training import TrainConfig, train
from trajslam_bench.training.selection import Candidate, candidates_from, select

pytestmark = pytest.mark.slow  # every test reads tiny training runs

TINY = {"learning_starts_episodes": 1, "batch_size": 8, "eval_every": 4, "eval_episodes": 1, "checkpoint_every": 4,
        "features_dim": 16, "net_arch": (16,), "n_envs": 1, "grid_pool": 2, "high_action": "goal",
        "env_kwargs": {"n_trajectories": 2, "grid_view": "maps"}}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Two tiny goal-action runs on the map channels (seeds 1 and 2) and one low-level run."""
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for seed in (1, 2):
        out[f"seed-{seed}"] = train(TrainConfig("high", "wall-1", 6, str(root / f"seed-{seed}"), seed=seed, **TINY),
                                    progress=False).out
    low = {k: v for k, v in TINY.items() if k not in ("grid_pool", "high_action", "env_kwargs")}
    out["low"] = train(TrainConfig("low", "landmarks-15", 6, str(root / "low"), env_kwargs={"n_trajectories": 2},
                                   **low), progress=False).out
    return out


def test_select_ranks_the_runs_by_their_held_out_means_and_resumes(runs, tmp_path):
    out = tmp_path / "sel"
    cands = candidates_from([str(runs["seed-1"]), f"second={runs['seed-2']}"])
    sel = select(cands, tracks=["wall-1-high"], seeds=[8], episodes=2, out=out, workers=1, progress=False)
    assert sel.level == "high" and sel.metric == "coverage" and sel.references == ["frontier"]
    assert set(sel.candidates) == {"seed-1", "second"}
    # the means are those of the episodes the folder's records.csv holds, computed here on their own
    with open(out / "records.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["track"] == "wall-1-high"]
    for name in ("seed-1", "second", "frontier"):
        mine = [float(r["coverage"]) for r in rows if r["high"] == name]
        assert len(mine) == 2
        assert sel.scores[name]["wall-1-high"]["mean"] == pytest.approx(np.mean(mine), abs=1e-6)
        assert sel.scores[name]["mean"] == pytest.approx(np.mean(mine), abs=1e-6)
    means = [sel.scores[n]["mean"] for n in sel.candidates]
    assert means == sorted(means, reverse=True) and sel.chosen == sel.candidates[0]
    fr = sel.scores["frontier"]["wall-1-high"]["per_seed"][0]
    assert sel.wins[sel.chosen]["frontier"]["wall-1-high"] == int(sel.scores[sel.chosen]["wall-1-high"]["per_seed"][0]
                                                                 >= fr)
    doc = json.loads((out / "selection.json").read_text())
    assert doc["chosen"] == sel.chosen and doc["heldout_seeds"] == [8] and doc["episodes_per_seed"] == 2
    assert f"`{sel.chosen}`" in (out / "selection.md").read_text()
    # each candidate was registered with its training manifest: it plays the map channels and goals
    manifest = json.loads((out / "candidates" / "second-high" / "manifest.json").read_text())
    assert manifest["config"]["env_kwargs"]["grid_view"] == "maps" and manifest["config"]["high_action"] == "goal"
    # a second selection reads every episode from the store: the same numbers, nothing scored again
    store = out / ".cache" / "records.jsonl"
    before = store.read_bytes()
    again = select(cands, tracks=["wall-1-high"], seeds=[8], episodes=2, out=out, workers=1, progress=False)
    assert again.scores == sel.scores and store.read_bytes() == before


def test_select_refuses_test_seeds_clashing_names_and_mixed_levels(runs, tmp_path):
    cands = candidates_from([str(runs["seed-1"])])
    with pytest.raises(ValueError, match="test seeds"):
        select(cands, seeds=[8, 12], out=tmp_path / "a", progress=False)
    with pytest.raises(ValueError, match="registered high-level agent"):
        select([Candidate("frontier", runs["seed-1"] / "model.zip", runs["seed-1"] / "manifest.json")],
               seeds=[8], out=tmp_path / "b", progress=False)
    with pytest.raises(ValueError, match="two candidates named"):
        candidates_from([f"x={runs['seed-1']}", f"x={runs['seed-2']}"])
    with pytest.raises(ValueError, match="give the level"):
        select(candidates_from([str(runs["seed-1"]), str(runs["low"])]), seeds=[8], out=tmp_path / "c",
               progress=False)
    with pytest.raises(ValueError, match="not high-level tracks"):
        select(cands, tracks=["wall-1-low"], seeds=[8], out=tmp_path / "d", progress=False)
    with pytest.raises(FileNotFoundError, match="model.zip"):
        candidates_from([str(tmp_path)])
    assert not (tmp_path / "a").exists() and not (tmp_path / "d").exists()  # refused before anything was written


def test_select_checks_every_checkpoint_before_any_episode(runs, tmp_path):
    # a high-level run's checkpoint named as a low-level candidate is refused by its spaces
    bad = tmp_path / "bad.zip"
    shutil.copyfile(runs["seed-1"] / "model.zip", bad)
    with pytest.raises(CheckpointError):
        select([Candidate("bad", bad)], level="low", tracks=["wall-1-low"], seeds=[8], out=tmp_path / "s",
               progress=False)
    assert not (tmp_path / "s" / ".cache").exists()


def test_best_adds_each_run_s_best_model(runs):
    names = [c.name for c in candidates_from([str(runs["seed-1"])], best=True)]
    assert names[0] == "seed-1"
    assert names[1:] == (["seed-1-best"] if (runs["seed-1"] / "best_model.zip").is_file() else [])


def test_select_cli_reports_bad_input_with_exit_2(runs, tmp_path, capsys):
    assert main(["select", str(runs["seed-1"]), "--seeds", "12", "--out", str(tmp_path / "o")]) == 2
    assert "test seeds" in capsys.readouterr().err
    assert main(["select", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "no such run folder" in capsys.readouterr().err


def test_the_low_level_rule_is_the_ratio_to_shortest_path_within_the_collision_limit(runs, tmp_path):
    out = tmp_path / "low"
    sel = select(candidates_from([f"tiny={runs['low']}"]), tracks=["landmarks-30-low"], seeds=[9], episodes=2,
                 out=out, workers=1, progress=False)
    assert sel.level == "low" and sel.metric == "rmse_landmarks" and sel.references == ["shortest-path"]
    with open(out / "records.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["track"] == "landmarks-30-low"]
    mine = [r for r in rows if r["low"] == "tiny"]
    ref = [r for r in rows if r["low"] == "shortest-path"]
    assert len(mine) == len(ref) == 2 and all(r["status"] == "ok" for r in mine + ref)
    ratio = np.mean([float(r["rmse_landmarks"]) for r in mine]) / np.mean([float(r["rmse_landmarks"]) for r in ref])
    collided = np.mean([r["collided"] == "True" for r in mine])
    limit = max(0.01, np.mean([r["collided"] == "True" for r in ref]))
    entry = sel.scores["tiny"]
    assert entry["ratio"] == pytest.approx(ratio, rel=1e-5) and entry["collision_rate"] == pytest.approx(collided)
    assert entry["eligible"] is bool(collided <= limit)
    assert "ratio to shortest-path" in (out / "selection.md").read_text()
    ours, theirs = sel.scores["tiny"]["landmarks-30-low"]["per_seed"], sel.scores["shortest-path"]["landmarks-30-low"]
    assert sel.wins["tiny"]["shortest-path"]["landmarks-30-low"] == int(ours[0] < theirs["per_seed"][0])
