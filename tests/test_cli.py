"""The ``trajslam-bench`` command line, end to end."""

from __future__ import annotations

import json

import cv2
import mujoco
import numpy as np
import pytest

from trajslam_bench.cli import main
from trajslam_bench.estimation import load_trace, replay
from trajslam_bench.world import scenario_names

REQUIRED = {"seed", "episode", "high", "low", "rmse_position", "rmse_orientation", "rmse_landmarks", "coverage",
            "trajectories", "collision_free", "collided"}


def test_scenarios_lists_every_scenario(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in scenario_names():
        assert name in out


def test_arena_writes_loadable_mjcf_and_picture(tmp_path):
    xml, png = tmp_path / "arena.xml", tmp_path / "top.png"
    assert main(["arena", "walls-15", "--seed", "12", "-o", str(xml), "--png", str(png)]) == 0
    model = mujoco.MjModel.from_xml_path(str(xml))
    assert model.nu == 2
    image = cv2.imread(str(png))
    assert image is not None and image.shape[0] > 300 and image.std() > 10


def test_bad_input_is_a_clear_error(capsys):
    assert main(["arena", "no-such-scenario", "--png", "x.png"]) == 2
    assert "unknown scenario 'no-such-scenario'" in capsys.readouterr().err
    assert main(["arena", "walls-15", "--rays", "0", "--png", "x.png"]) == 2
    assert "n_rays" in capsys.readouterr().err
    assert main(["run", "wall-1", "--low", "teleport", "--seeds", "12"]) == 2
    assert "unknown low-level agent 'teleport'" in capsys.readouterr().err


def test_run_writes_json_traces_and_a_picture(tmp_path, capsys):
    out, traces, picture = tmp_path / "out.json", tmp_path / "traces", tmp_path / "map.png"
    code = main(["run", "wall-1", "--high", "random", "--low", "shortest-path", "--seeds", "12,98", "--episodes", "1",
                 "--trajectories", "3", "--json", str(out), "--trace", str(traces), "--render", str(picture),
                 "--quiet"])
    assert code == 0
    table = capsys.readouterr().out
    assert "coverage" in table and "all" in table
    payload = json.loads(out.read_text())
    assert len(payload["episodes"]) == 2
    for e in payload["episodes"]:
        assert REQUIRED <= set(e)
        assert e["high"] == "random" and e["low"] == "shortest-path"
    files = sorted(traces.glob("*.npz"))
    assert len(files) == 2
    trace = load_trace(files[0])
    again = replay(trace)
    np.testing.assert_allclose(again["x_est"], trace["x_est"], atol=1e-9, equal_nan=True)
    assert cv2.imread(str(picture)) is not None


def test_render_format_is_checked_before_any_episode_runs(tmp_path, capsys):
    assert main(["run", "wall-1", "--seeds", "12", "--render", str(tmp_path / "out.avi"), "--quiet"]) == 2
    assert "--render must end in .gif, .mp4 or .png" in capsys.readouterr().err


def test_consistency_prints_nees_and_nis_per_profile(tmp_path, capsys):
    out = tmp_path / "consistency.json"
    assert main(["consistency", "landmarks-15", "--profiles", "calibrated,thesis", "--seeds", "12",
                 "--trajectories", "3", "--json", str(out), "--quiet"]) == 0
    table = capsys.readouterr().out
    assert "NEES" in table and "calibrated" in table and "thesis" in table
    rows = json.loads(out.read_text())
    by_name = {r["profile"]: r for r in rows}
    # the thesis filter's state noise makes it grossly inconsistent; the calibrated one is not
    assert by_name["thesis"]["nees"]["mean"] > 10 * by_name["calibrated"]["nees"]["mean"]
    assert 0.5 < by_name["calibrated"]["nis"]["mean"] < 4.0
