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


def test_bad_input_is_a_clear_error(capsys, tmp_path):
    assert main(["arena", "no-such-scenario", "--png", str(tmp_path / "x.png")]) == 2
    assert "unknown scenario 'no-such-scenario'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["arena", "walls-15", "--rays", "0", "--png", "x.png"])
    assert exc.value.code == 2 and "--rays: must be >= 1" in capsys.readouterr().err
    assert main(["run", "wall-1", "--low", "teleport", "--seeds", "12"]) == 2
    err = capsys.readouterr().err
    assert "unknown low-level agent 'teleport'" in err and "shortest-path" in err  # it lists the known ones


@pytest.mark.parametrize("seeds,message", [("12,-5", "seeds must be >= 0, got -5"),
                                           ("12,98,12", "seed 12 is repeated")])
def test_bad_seeds_name_the_option_and_value(seeds, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "wall-1", "--seeds", seeds])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "--seeds" in err and message in err


def test_outputs_are_checked_before_any_episode_runs(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    cases = [(["--json", str(blocker / "out.json")], "--json"), (["--json", str(tmp_path / "out.txt")], "--json"),
             (["--trace", str(blocker)], "--trace"), (["--render", str(tmp_path / "out.avi")], "--render")]
    for extra, option in cases:
        assert main(["run", "wall-1", "--seeds", "12", "--quiet", *extra]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"trajslam-bench: error: {option}:") and "Errno" not in err, err
    assert main(["arena", "walls-15", "--png", str(tmp_path / "top.tif")]) == 2
    err = capsys.readouterr().err
    assert "--png" in err and ".png" in err and "cv2" not in err
    assert main(["arena", "walls-15", "-o", str(blocker / "arena.xml")]) == 2
    assert "-o/--output" in capsys.readouterr().err
    assert not list(tmp_path.rglob("*.part")) and sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_fixed_needs_sensing_sites_and_is_refused_before_running(capsys):
    assert main(["run", "landmarks-15", "--high", "fixed", "--seeds", "12", "--quiet"]) == 2
    assert "--high fixed: scenario 'landmarks-15' has no sensing sites" in capsys.readouterr().err


def test_version_help_and_listings(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "250")  # argparse wraps help at hyphens otherwise
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.startswith("trajslam-bench ")
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = capsys.readouterr().out
    for name in ("frontier", "nearest-landmark", "greedy-uncertainty", "shortest-path", "fixed"):
        assert name in text
    assert main(["agents"]) == 0
    out = capsys.readouterr().out
    assert "nearest-landmark" in out and "privileged" in out
    assert main(["tracks"]) == 0
    assert "landmarks-30-low" in capsys.readouterr().out


@pytest.mark.slow  # runs episodes in worker processes or trains
def test_run_writes_json_traces_and_a_picture(tmp_path, capsys):
    out, traces, picture = tmp_path / "out.json", tmp_path / "traces", tmp_path / "map.png"
    code = main(["run", "wall-1", "--high", "random", "--low", "shortest-path", "--seeds", "12,98", "--episodes", "1",
                 "--trajectories", "3", "--json", str(out), "--trace", str(traces), "--render", str(picture),
                 "--quiet"])
    assert code == 0
    table = capsys.readouterr().out
    assert "coverage" in table and "all" in table
    assert "RMSE of the robot position (m)" in table  # the table explains its columns
    strict = dict(parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    payload = json.loads(out.read_text(), **strict)
    assert len(payload["episodes"]) == 2
    run = json.loads((tmp_path / "out.run.json").read_text(), **strict)
    assert run["config"]["scenario"] == "wall-1" and "safety" in run["config"]  # the whole config
    assert run["high"] == "random" and run["level"] == "low" and run["seeds"] == [12, 98]
    assert run["environment"]["packages"]["mujoco"] and run["environment"]["cpu"]["numpy_dispatch"]
    for e in payload["episodes"]:  # the earlier layout's episode records, as other tools read them
        assert REQUIRED <= set(e) and {"collided", "coverage", "rmse_landmarks", "rmse_position"} <= set(e)
        assert e["high"] == "random" and e["low"] == "shortest-path" and len(e["per_trajectory"]) >= 1
    pd = pytest.importorskip("pandas")
    frame = pd.read_json(out)  # one tidy row per episode
    assert len(frame) == 2 and list(frame.columns[:3]) == ["agent", "partner", "level"]
    assert frame["agent"].tolist() == ["shortest-path"] * 2 and frame["partner"].tolist() == ["random"] * 2
    assert frame["seed"].tolist() == [12, 98]
    np.testing.assert_allclose(frame["rmse_position"], [e["rmse_position"] for e in payload["episodes"]])
    trajectories = pd.read_json(tmp_path / "out.trajectories.json")
    assert len(trajectories) == sum(len(e["per_trajectory"]) for e in payload["episodes"])
    assert {"agent", "seed", "episode", "trajectory", "rmse_position", "predicted_collides"} <= set(trajectories)
    files = sorted(traces.glob("*.npz"))
    assert len(files) == 2
    trace = load_trace(files[0])
    again = replay(trace)
    np.testing.assert_allclose(again["x_est"], trace["x_est"], atol=1e-9, equal_nan=True)
    assert cv2.imread(str(picture)) is not None


def _sigint_as_in_a_terminal() -> None:
    """Give the child the default SIGINT disposition a terminal's command has. A test run
    started in the background by a non-interactive shell ignores SIGINT, and a child
    inherits that (Python then keeps ignoring it), so Ctrl-C would never reach it."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow
def test_ctrl_c_keeps_finished_episodes_and_exits_130(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run.json"
    proc = subprocess.Popen([sys.executable, "-m", "trajslam_bench.cli", "run", "landmarks-15", "--seeds", "12",
                             "--episodes", "20", "--trajectories", "2", "--json", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
                            preexec_fn=_sigint_as_in_a_terminal)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if out.exists() and len(json.loads(out.read_text())["episodes"]) >= 1:
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted after" in stderr
    kept = json.loads(out.read_text())["episodes"]
    assert 1 <= len(kept) < 20 and "coverage" in stdout and "all" in stdout
    assert not list(tmp_path.glob("*.part"))


def test_consistency_prints_nees_and_nis_per_profile(tmp_path, capsys):
    out = tmp_path / "consistency.json"
    assert main(["consistency", "landmarks-15", "--profiles", "calibrated,thesis", "--seeds", "12",
                 "--trajectories", "3", "--json", str(out), "--quiet"]) == 0
    table = capsys.readouterr().out
    assert "NEES" in table and "calibrated" in table and "thesis" in table
    rows = json.loads(out.read_text())
    by_name = {r["profile"]: r for r in rows}
    # the thesis filter's state noise makes it grossly inconsistent; the calibrated one is not
    assert by_name["thesis"]["nees"]["fraction_within"] < 0.6 < 0.85 < by_name["calibrated"]["nees"]["fraction_within"]
    assert by_name["thesis"]["rmse_position"] > 5 * by_name["calibrated"]["rmse_position"]
    assert 0.5 < by_name["calibrated"]["nis"]["mean"] < 4.0


@pytest.mark.slow
def test_ctrl_c_stops_the_leaderboard_pool_and_the_next_run_resumes(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "lb"
    cmd = [sys.executable, "-m", "trajslam_bench.cli", "leaderboard", "--tracks", "wall-1-low", "--agents",
           "shortest-path", "--episodes", "2", "--workers", "2", "--no-pictures", "--quiet", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    # a terminal's Ctrl-C reaches the whole process group: the command and its pool workers
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env,
                            start_new_session=True, preexec_fn=_sigint_as_in_a_terminal)
    store = out / ".cache" / "records.jsonl"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if store.exists() and len(store.read_text().splitlines()) >= 2:
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    kept = len(store.read_text().splitlines())
    assert 2 <= kept < 10
    again = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "wrote the leaderboard of 10 episodes" in again.stdout
    assert len(store.read_text().splitlines()) == 10  # the kept ones were not scored twice


@pytest.mark.slow
def test_register_then_run_in_a_fresh_folder_finds_the_agent(tmp_path):
    """``register`` writes ./baselines/NAME-LEVEL and ``run --low NAME`` in the same folder loads it."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = {k: v for k, v in os.environ.items() if k != "TRAJSLAM_BENCH_BASELINES"}
    env["PYTHONPATH"] = os.pathsep.join([str(root), env.get("PYTHONPATH", "")])

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "trajslam_bench.cli", *args], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=300)

    before = cli("run", "landmarks-15", "--low", "mine", "--seeds", "12", "--trajectories", "1", "--quiet")
    assert before.returncode == 2 and "unknown low-level agent 'mine'" in before.stderr
    reg = cli("register", "mine", "--level", "low", "--checkpoint", str(root / "baselines" / "td3-low" / "model.zip"))
    assert reg.returncode == 0, reg.stderr
    assert (tmp_path / "baselines" / "mine-low" / "manifest.json").is_file() and "note:" not in reg.stdout
    listed = cli("agents", "--level", "low")
    assert listed.returncode == 0 and "mine" in listed.stdout
    run = cli("run", "landmarks-15", "--low", "mine", "--seeds", "12", "--trajectories", "1", "--quiet",
              "--json", "out.json")
    assert run.returncode == 0, run.stderr
    assert json.loads((tmp_path / "out.json").read_text())["episodes"][0]["low"] == "mine"
    elsewhere = cli("register", "other", "--level", "low", "--out", str(tmp_path / "shelf"),
                    "--checkpoint", str(root / "baselines" / "td3-low" / "model.zip"))
    assert elsewhere.returncode == 0 and "TRAJSLAM_BENCH_BASELINES=" in elsewhere.stdout


@pytest.mark.slow
def test_python_dash_m_runs_the_command_line(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[1]),
                                                        os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "trajslam_bench", "scenarios"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "walls-15" in proc.stdout, proc.stderr
    bad = subprocess.run([sys.executable, "-m", "trajslam_bench", "no-such-command"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "invalid choice" in bad.stderr


def test_every_command_has_a_plain_text_description(capsys, monkeypatch):
    from trajslam_bench.cli import build_parser

    monkeypatch.setenv("COLUMNS", "250")
    parser = build_parser()
    assert "``" not in parser.description and "benchmark" in parser.description
    sub = next(a for a in parser._actions if a.dest == "command")
    assert {"scenarios", "tracks", "zoo-hyperparams"} <= set(sub.choices)
    for name, command in sub.choices.items():
        assert command.description and len(command.description) > 40, name
        assert "``" not in command.description and ":class:" not in command.description, name
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "``" not in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["tracks", "--help"])
    assert "partner" in capsys.readouterr().out
    assert main(["zoo-hyperparams"]) == 0
    assert capsys.readouterr().out.strip().endswith("td3.yml")


def test_run_json_names_the_high_level_agent_when_only_high_is_given(tmp_path, capsys):
    pd = pytest.importorskip("pandas")
    out = tmp_path / "high.json"
    assert main(["run", "landmarks-15", "--high", "random", "--seeds", "12", "--trajectories", "1", "--json", str(out),
                 "--quiet"]) == 0
    row = pd.read_json(out).iloc[0]
    assert (row["agent"], row["partner"], row["level"]) == ("random", "shortest-path", "high")
    assert json.loads((tmp_path / "high.run.json").read_text())["level"] == "high"
    assert main(["run", "landmarks-15", "--high", "random", "--level", "low", "--seeds", "12", "--trajectories", "1",
                 "--json", str(out), "--quiet"]) == 0
    assert pd.read_json(out).iloc[0]["agent"] == "shortest-path"


def test_an_interrupted_run_raises_run_interrupted_with_the_finished_episodes(tmp_path):
    from trajslam_bench.agents.low_level import ShortestPath
    from trajslam_bench.bench.scenario_run import RunInterrupted, run_scenario
    from trajslam_bench.envs.episode import EpisodeConfig
    from trajslam_bench.registry import register_agent

    class StopsInTheSecondEpisode(ShortestPath):
        episodes = 0

        def reset(self, seed=None):
            super().reset(seed)
            type(self).episodes += 1

        def act(self, observation, context=None):
            if type(self).episodes > 1:
                raise KeyboardInterrupt
            return super().act(observation, context)

    register_agent("low", "stops-in-the-second-episode", StopsInTheSecondEpisode)
    out = tmp_path / "run.json"
    with pytest.raises(RunInterrupted) as caught:
        run_scenario(EpisodeConfig(scenario="wall-1", n_trajectories=2), "random", "stops-in-the-second-episode",
                     [12], 3, json_path=str(out), progress=False)
    assert isinstance(caught.value, KeyboardInterrupt)  # what callers that catch Ctrl-C already handle
    assert [(r.seed, r.episode, r.status) for r in caught.value.records] == [(12, 0, "ok")]
    assert len(json.loads(out.read_text())["episodes"]) == 1
