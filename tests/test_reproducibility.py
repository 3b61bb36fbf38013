"""Numbers that travel: the environment fingerprint, CPU-independent scores, and ``trajslam-bench verify``."""

from __future__ import annotations

import copy
import gzip
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from trajslam_bench.bench.leaderboard import RECORDS_JSON, load_records, run_leaderboard
from trajslam_bench.bench.tracks import get_track, tracks
from trajslam_bench.bench.verify import compare_records, sample_records, verify_leaderboard
from trajslam_bench.cli import main
from trajslam_bench.fingerprint import environment_fingerprint, fingerprint_differences

ROOT = Path(__file__).resolve().parents[1]
# an older x86-64 CPU on this one: torch's generic kernels, numpy without AVX2/FMA/AVX-512, numba for a generic target
EMULATED = {"ATEN_CPU_CAPABILITY": "default", "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
            "NUMBA_CPU_NAME": "generic"}


def _env(**extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in EMULATED}
    return {**env, "PYTHONPATH": os.pathsep.join(sys.path), **extra}


# ---------------------------------------------------------------------------- fingerprint
@pytest.mark.slow
def test_the_fingerprint_names_the_stack_and_the_cpu_and_sees_an_emulated_one():
    from importlib.metadata import version

    fp = environment_fingerprint()
    assert fp["packages"]["numpy"] == version("numpy") and fp["packages"]["mujoco"] == version("mujoco")
    assert fp["packages"]["torch"] == version("torch") and fp["packages"]["stable-baselines3"]
    assert fp["cpu"]["model"] and fp["cpu"]["numpy_dispatch"] and fp["cpu"]["torch_capability"]
    json.dumps(fp)  # plain JSON
    code = "import json; from trajslam_bench.fingerprint import environment_fingerprint as f; print(json.dumps(f()))"
    other = json.loads(subprocess.run([sys.executable, "-c", code], env=_env(**EMULATED), capture_output=True,
                                      text=True, check=True, timeout=120).stdout)
    assert other["cpu"]["torch_capability"] == "DEFAULT" and other["cpu"]["numba_cpu"] == "generic"
    assert other["variables"]["ATEN_CPU_CAPABILITY"] == "default"
    diffs = fingerprint_differences(fp, other)
    assert any(d.startswith("cpu.torch_capability:") for d in diffs)
    assert any(d.startswith("variables.ATEN_CPU_CAPABILITY: unset recorded, default here") for d in diffs)
    assert fingerprint_differences(fp, fp) == []
    changed = copy.deepcopy(fp)
    changed["packages"]["numpy"] = "0.0.1"
    assert fingerprint_differences(fp, changed) == [f"packages.numpy: {fp['packages']['numpy']} recorded, 0.0.1 here"]
    assert "no environment fingerprint" in fingerprint_differences({}, fp)[0]


def test_the_pytest_benchmark_option_fits_the_installed_version(tmp_path):
    from importlib.metadata import version

    from packaging.version import Version

    from trajslam_bench.bench.pytest_plugin import benchmark_json_option

    value = benchmark_json_option(tmp_path / "b.json")
    if Version(version("pytest-benchmark")) >= Version("5.3"):
        assert isinstance(value, Path)
    else:
        assert hasattr(value, "write")
        value.close()


# ---------------------------------------------------------------------------- CPU-independent actions
_ACTIONS = """
import json, numpy as np
from trajslam_bench.envs import HighLevelEnv, LowLevelEnv
from trajslam_bench.envs.observations import MAP_VIEWS, context_grid
from trajslam_bench.registry import agent_spec
out = {}
for level, Env in (("low", LowLevelEnv), ("high", HighLevelEnv)):
    agent = agent_spec(level, "td3").build()
    env = Env(scenario="wall-1")
    obs, _ = env.reset(seed=98)
    acts, gaps = [], []
    for _ in range(4):
        context = env.episode.context(level)
        a = agent.act(obs, context)
        # an agent trained on map channels draws them from the context, as it does on a track
        view = getattr(agent, "grid_view", None)
        seen = {**obs, "grid": context_grid(context, grid_view=view)} if view in MAP_VIEWS else obs
        b, _ = agent.model.predict(seen, deterministic=True)
        acts.append(a.hex() if hasattr(a, "hex") else [float(x).hex() for x in a])
        # the policy's own output (a goal policy's goal, before it is planned to a sensing location)
        gaps.append(float(np.abs(agent.policy_action(seen) - b).max()))
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            obs, _ = env.reset(seed=99)
    out[level] = {"actions": acts, "gap": max(gaps)}
print(json.dumps(out))
"""


@pytest.mark.slow
def test_learned_actions_are_the_same_under_other_cpu_kernels():
    host = json.loads(subprocess.run([sys.executable, "-c", _ACTIONS], env=_env(), capture_output=True, text=True,
                                     check=True, timeout=300).stdout)
    other = json.loads(subprocess.run([sys.executable, "-c", _ACTIONS], env=_env(**EMULATED), capture_output=True,
                                      text=True, check=True, timeout=300).stdout)
    for level in ("low", "high"):
        assert host[level]["actions"] == other[level]["actions"], level  # bit for bit
        # the float64 path is the float32 policy's action, to float32's precision
        assert 0 < host[level]["gap"] < 1e-5


def test_learned_actions_lie_on_the_rounding_grid():
    from trajslam_bench.agents.inference import ACTION_GRID, round_action

    a = round_action([0.1234567890123, -0.5, 1.0])
    assert np.all(np.abs(a / ACTION_GRID - np.rint(a / ACTION_GRID)) == 0)
    assert np.allclose(a, [0.1234567890123, -0.5, 1.0], atol=ACTION_GRID)


@pytest.mark.slow
def test_episodes_are_the_same_under_emulated_cpus(tmp_path):
    """Classic and learned agents at both levels: the records do not depend on the kernel set."""
    def run(out: Path, env: dict, high: str, low: str) -> list[dict]:
        subprocess.run([sys.executable, "-m", "trajslam_bench.cli", "run", "wall-1", "--high", high, "--low", low,
                        "--seeds", "98", "--episodes", "1", "--quiet", "--json", str(out)], env=env, check=True,
                       capture_output=True, timeout=600)
        return json.loads(out.read_text())["episodes"]

    for high, low in (("frontier", "greedy-uncertainty"), ("td3", "td3")):
        a = run(tmp_path / f"host-{high}.json", _env(), high, low)
        b = run(tmp_path / f"emulated-{high}.json", _env(**EMULATED), high, low)
        assert len(a) == len(b) == 1
        for x, y in zip(a, b):
            verdict, _, diffs = compare_records(x, y)
            assert verdict == "exact", (high, low, diffs[:5])


# ---------------------------------------------------------------------------- verify
def _record(**change) -> dict:
    return {"track": "t", "high": "a", "low": "b", "seed": 1, "episode": 0, "coverage": 50.0, "rmse_landmarks": 0.03,
            "collided": False, "ticks": 120, "aborted": None, "wall_time_s": 1.0,
            "per_trajectory": [{"rmse_position": 0.01, "collided": False}], "status": "ok", **change}


def test_compare_records_tells_exact_last_digits_and_diverged_apart():
    base = _record()
    assert compare_records(base, _record(wall_time_s=9.0))[0] == "exact"  # timings are not scores
    verdict, rel, diffs = compare_records(base, _record(rmse_landmarks=0.03 * (1 + 1e-12)))
    assert verdict == "last-digits" and 0 < rel < 1e-9 and diffs == []
    verdict, _, diffs = compare_records(base, _record(rmse_landmarks=0.031))
    assert verdict == "diverged" and diffs[0].startswith("rmse_landmarks: 0.03 stored, 0.031 re-scored")
    assert compare_records(base, _record(ticks=121))[0] == "diverged"
    assert compare_records(base, _record(collided=True))[0] == "diverged"
    nested = _record(per_trajectory=[{"rmse_position": 0.02, "collided": False}])
    assert "per_trajectory[0].rmse_position" in compare_records(base, nested)[2][0]
    assert compare_records(base, _record(aborted="collision"))[0] == "diverged"
    assert compare_records(_record(coverage=None), _record(coverage=None))[0] == "exact"


def test_the_sample_covers_every_track_agent_and_seed_of_the_committed_leaderboard():
    records = load_records(ROOT / "leaderboard")
    levels = {t.name: t.level for t in tracks()}
    picked = sample_records(records, 100, levels)
    assert len(picked) == 100 and picked == sample_records(records, 100, levels)
    agent = lambda r: r["high"] if levels[r["track"]] == "high" else r["low"]  # noqa: E731
    assert {(r["track"], agent(r)) for r in picked} == {(r["track"], agent(r)) for r in records}
    for name in {r["track"] for r in records}:
        assert {r["seed"] for r in picked if r["track"] == name} == set(get_track(name).seeds), name
    assert len({(r["track"], r["high"], r["low"], r["seed"], r["episode"]) for r in picked}) == 100
    assert sample_records(records[:7], 100, levels) == records[:7]


@pytest.mark.slow
def test_verify_confirms_a_leaderboard_and_names_a_record_edited_by_hand(tmp_path, capsys):
    out = tmp_path / "lb"
    run_leaderboard(["wall-1-low"], ["shortest-path", "random"], episodes=1, out=out, workers=1, pictures=False,
                    progress=False)
    report = verify_leaderboard(out, sample=4, workers=1, progress=False)
    assert report.passed and report.counts() == {"exact": 4, "last-digits": 0, "diverged": 0}
    assert report.environment == []  # the same stack and CPU
    assert {(m.track, m.agent) for m in report.means} == {("wall-1-low", "shortest-path"), ("wall-1-low", "random")}
    assert all(m.inside and m.committed == m.rescored for m in report.means)
    assert not any("episode configuration changed" in n for n in report.notes)

    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["tracks"][0]["config_digest"] == get_track("wall-1-low").config_digest()
    manifest["tracks"][0]["config_digest"] = "0" * 16  # records written under other settings
    (out / "manifest.json").write_text(json.dumps(manifest))
    notes = verify_leaderboard(out, sample=1, workers=1, progress=False).notes
    assert any("wall-1-low: its episode configuration changed" in n for n in notes), notes

    records = load_records(out)
    edited = next(r for r in records if r["low"] == "shortest-path" and r["seed"] == 98)
    edited["rmse_landmarks"] = edited["rmse_landmarks"] / 2  # a better score, by hand
    (out / RECORDS_JSON).write_bytes(gzip.compress(json.dumps(records).encode()))
    assert main(["verify", str(out), "--sample", "100", "--workers", "1", "--quiet",
                 "--json", str(tmp_path / "report.json")]) == 1
    text = capsys.readouterr().out
    assert "diverged    wall-1-low shortest-path seed 98 episode 0" in text
    assert "rmse_landmarks:" in text and "FAILED" in text
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["counts"] == {"exact": 9, "last-digits": 0, "diverged": 1} and not report["passed"]


def test_verify_refuses_a_folder_without_records(tmp_path):
    with pytest.raises(FileNotFoundError, match="no records.json.gz"):
        verify_leaderboard(tmp_path, progress=False)
    assert main(["verify", str(tmp_path), "--quiet"]) == 2


@pytest.mark.slow
def test_a_leaderboard_from_committed_records_scores_only_the_agents_that_changed(tmp_path, capsys):
    first = tmp_path / "first"
    args = dict(episodes=1, workers=1, pictures=False, progress=False)
    run_leaderboard(["wall-1-low"], ["shortest-path", "random"], out=first, **args)
    committed = {(r["low"], r["seed"]): r for r in load_records(first)}
    # the store (.cache/) lost, as on a fresh clone: nothing runs again, to the wall time of each episode
    again = run_leaderboard(["wall-1-low"], ["shortest-path", "random"], out=tmp_path / "second", from_records=first,
                            **args)
    assert len(again) == 10 and all(r.as_dict() == committed[(r.low, r.seed)] for r in again)
    # an agent of another version since: its episodes run again (the same numbers, other wall times), the rest not
    manifest = json.loads((first / "manifest.json").read_text())
    next(a for a in manifest["agents"] if a["name"] == "random")["version"] = "0"
    (first / "manifest.json").write_text(json.dumps(manifest))
    third = run_leaderboard(["wall-1-low"], ["shortest-path", "random"], out=tmp_path / "third", from_records=first,
                            **args)
    for r in third:
        old = committed[(r.low, r.seed)]
        assert (r.as_dict() == old) == (r.low == "shortest-path"), r.low
        assert r.rmse_landmarks == old["rmse_landmarks"]
    assert main(["leaderboard", "--tracks", "wall-1-low", "--out", str(tmp_path / "x"), "--quiet",
                 "--from-records", str(tmp_path / "nowhere")]) == 2
    assert "--from-records needs a leaderboard folder" in capsys.readouterr().err
