"""The shipped TD3 agents: registered by name, loadable, playing real episodes; bad checkpoints refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from trajslam_bench.agents.sb3_policy import CheckpointError, SB3Policy
from trajslam_bench.bench.runner import run_episode
from trajslam_bench.bench.tracks import get_track
from trajslam_bench.envs.episode import EpisodeConfig
from trajslam_bench.envs.observations import observation_fingerprint
from trajslam_bench.registry import agent_spec, make_agent

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = {"low": ROOT / "baselines" / "td3-low", "high": ROOT / "baselines" / "td3-high"}


@pytest.mark.parametrize("level", ["low", "high"])
def test_shipped_agent_is_registered_with_its_training_manifest(level):
    spec = agent_spec(level, "td3")
    assert spec.learned and spec.weights and Path(spec.weights).name == "model.zip"
    m = spec.manifest
    for key in ("scenario", "reward", "partner", "steps", "seed", "wall_time_s", "commit", "observation_fingerprint",
                "eval", "command", "hyperparameters"):
        assert key in m, key
    # the layout of the grid view it was trained on (the thesis's egocentric window or the map channels) and of
    # the way its action is read (a polar sensing location or a goal on the map)
    view = m["config"]["env_kwargs"].get("grid_view", "egocentric")
    action = m["config"].get("high_action", "polar")
    assert m["observation_fingerprint"] == observation_fingerprint(level, EpisodeConfig(grid_view=view), action)
    assert m["wall_time_s"] <= 2 * 3600
    folder = SHIPPED[level]
    assert (folder / m["files"]["learning_curve"]).is_file() and (folder / "progress.csv").is_file()
    assert (folder / "model.zip").stat().st_size < 8e6
    assert m["command"].startswith(f"trajslam-bench train {level} {m['scenario']} --steps {m['steps']} ")


@pytest.mark.parametrize("level", ["low", "high"])
def test_shipped_agent_plays_an_episode_of_its_track(level):
    track = get_track("wall-1-low" if level == "low" else "wall-1-high")
    agent = make_agent(level, "td3")
    config = EpisodeConfig(scenario=track.scenario, n_trajectories=3)
    high, low = (agent, track.partner) if level == "high" else (track.partner, agent)
    record = run_episode(config, high, low, seed=31, episode_index=0)
    assert record.status == "ok" and record.aborted is None
    assert record.trajectories >= 1 and np.isfinite(record.rmse_landmarks) and 0 <= record.coverage <= 100
    assert record.high == ("td3" if level == "high" else track.partner)


def test_bad_checkpoints_are_refused_naming_the_file_and_the_mismatch(tmp_path):
    low = SHIPPED["low"]
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        SB3Policy(tmp_path / "missing.zip", level="low")
    cut = tmp_path / "cut.zip"
    cut.write_bytes((low / "model.zip").read_bytes()[:5000])
    with pytest.raises(CheckpointError, match=r"cut\.zip.*(truncated|damaged)"):
        SB3Policy(cut, level="low")
    with pytest.raises(CheckpointError, match="it is a low-level model"):
        SB3Policy(low / "model.zip", level="high")
    other = json.loads((low / "manifest.json").read_text())
    other["observation_fingerprint"] = "0123456789abcdef"
    (tmp_path / "manifest.json").write_text(json.dumps(other))
    shutil.copy(low / "model.zip", tmp_path / "model.zip")
    with pytest.raises(CheckpointError, match="observation layout 0123456789abcdef"):
        SB3Policy(tmp_path / "model.zip", tmp_path / "manifest.json")
