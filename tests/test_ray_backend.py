"""The Ray backend: the same records as the local pool, workers that die, weights shipped once, the install hint.

The tests that need Ray share one local Ray instance with two CPUs, started by the
``ray_cluster`` fixture (and skipped where Ray is not installed); the install-hint test
runs without Ray: it hides Ray from a subprocess.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from trajslam_bench.agents import Agent
from trajslam_bench.bench import ResultStore, Track, evaluate, plan, run_leaderboard
from trajslam_bench.bench.leaderboard import load_records
from trajslam_bench.bench.scenario_run import run_scenario
from trajslam_bench.envs.episode import EpisodeConfig
from trajslam_bench.registry import AgentSpec, agent_spec

TINY = Track("tiny-low", 1, "wall-1", "low", "nearest-landmark", ("rmse_landmarks", "rmse_position"), False,
             seeds=(12, 98), episodes=2, config={"n_trajectories": 2}, description="two short episodes per seed")
TIMING = ("wall_time_s", "timings_s")
ROOT = Path(__file__).resolve().parents[1]


def _strip(record) -> dict:
    return {k: v for k, v in (record if isinstance(record, dict) else record.as_dict()).items() if k not in TIMING}


def _env() -> dict:
    # a pytest started here is a session of its own, not an xdist worker (pytest-benchmark reads
    # PYTEST_XDIST_WORKER and would stop timing)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_XDIST_")}
    return {**env, "PYTHONPATH": os.pathsep.join(sys.path), "COLUMNS": "250"}


class DiesOnce(Agent):
    """Goes straight; the process running its second episode dies, once (the marker file says it did)."""

    level = "low"

    def __init__(self, marker: str) -> None:
        super().__init__()
        self.marker, self.resets = marker, 0

    def reset(self, seed=None) -> None:
        super().reset(seed)
        self.resets += 1
        if self.resets == 2:
            try:
                os.close(os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            except FileExistsError:
                return
            os._exit(3)  # mid-batch: its first episode finished, unreported

    def act(self, observation, context=None):
        return np.zeros(3)


class AlwaysDies(Agent):
    level = "low"

    def act(self, observation, context=None):
        os._exit(3)


class Raises(Agent):
    """Raises at its first action; every call is counted in a file (shared by the processes)."""

    level = "low"

    def __init__(self, calls: str) -> None:
        super().__init__()
        self.calls = calls

    def act(self, observation, context=None):
        with open(self.calls, "a") as fh:
            fh.write("act\n")
        raise RuntimeError("boom")


@pytest.fixture(scope="module")
def ray_cluster():
    """A local Ray instance with two CPUs for the module; its address."""
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        ray.shutdown()
    info = ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    # the workers cannot import this test module: its agents travel by value, as a script's would
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield info.address_info["address"]
    ray.shutdown()


@pytest.mark.slow
def test_without_ray_the_backend_says_how_to_install_it(tmp_path):
    script = f"""
import sys
sys.modules["ray"] = None  # what an environment without Ray gives: import ray raises ImportError
from trajslam_bench.cli import main
from trajslam_bench.bench import evaluate, plan, get_track
out = {str(tmp_path / "lb")!r}
print("leaderboard", main(["leaderboard", "--tracks", "wall-1-low", "--agents", "random", "--episodes", "1",
                            "--backend", "ray", "--out", out, "--quiet"]))
print("run", main(["run", "wall-1", "--backend", "ray", "--json", {str(tmp_path / "run.json")!r}, "--quiet"]))
try:
    evaluate(plan([get_track("wall-1-low")], ["random"]), backend="ray", progress=False)
except ImportError as exc:
    print("evaluate", exc)
import pytest
print("pytest", int(pytest.main(["--benchmark", "--bench-backend", "ray", "--bench-tracks", "wall-1-low",
                                 "--bench-agents", "random", "--bench-episodes", "1", "--bench-out", out,
                                 "-p", "no:cacheprovider", "-q"])))
"""
    run = subprocess.run([sys.executable, "-c", script], env=_env(), capture_output=True, text=True, cwd=tmp_path,
                         timeout=300)
    hint = 'pip install "trajslam-bench[ray]"'
    assert "leaderboard 2" in run.stdout and "run 2" in run.stdout, run.stdout + run.stderr
    assert run.stderr.count(f"trajslam-bench: error: the Ray backend needs Ray; install it with: {hint}") == 2
    assert f"evaluate the Ray backend needs Ray; install it with: {hint}" in run.stdout
    assert "pytest 4" in run.stdout and f"--bench-backend ray: the Ray backend needs Ray; install it with: {hint}" \
        in run.stderr, run.stderr  # a usage error
    # before any episode ran: nothing scored, nothing written
    assert not (tmp_path / "lb" / ".cache").exists() and not (tmp_path / "run.json").exists()


def test_ray_address_needs_the_ray_backend(tmp_path, capsys):
    from trajslam_bench.cli import main

    assert main(["leaderboard", "--ray-address", "127.0.0.1:6379", "--out", str(tmp_path / "lb")]) == 2
    assert main(["run", "wall-1", "--ray-address", "127.0.0.1:6379"]) == 2
    assert capsys.readouterr().err.count("--ray-address needs --backend ray") == 2
    with pytest.raises(ValueError, match="unknown backend 'dask'; one of local, ray"):
        evaluate(plan([TINY], ["random"]), backend="dask")


@pytest.mark.slow
def test_a_shortened_leaderboard_is_the_same_on_ray(tmp_path, ray_cluster):
    # two other drivers on the same cluster at once: the command line, which finds it through the standard
    # variable, and pytest --benchmark, told its address. Their workers import the package the way the
    # driver's folder does (Ray puts that folder on their path), hence the repository root as cwd
    cli = subprocess.Popen([sys.executable, "-m", "trajslam_bench.cli", "leaderboard", "--tracks", "wall-1-low",
                            "--agents", "random,shortest-path", "--episodes", "1", "--no-pictures", "--quiet",
                            "--backend", "ray", "--out", str(tmp_path / "ray")], env={**_env(), "RAY_ADDRESS":
                           ray_cluster}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    plugin = subprocess.Popen([sys.executable, "-m", "pytest", "--benchmark", "--bench-backend", "ray",
                               "--bench-ray-address", ray_cluster, "--bench-tracks", "wall-1-low", "--bench-agents",
                               "shortest-path", "--bench-episodes", "1", "--bench-out", str(tmp_path / "plugin"),
                               "-p", "no:cacheprovider", "-q"], env=_env(), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=ROOT)
    # while they start, the same episodes on the local pool
    local = run_leaderboard(["wall-1-low"], ["random", "shortest-path"], episodes=1, out=tmp_path / "local",
                            workers=2, pictures=False, progress=False)
    cli_out, cli_err = cli.communicate(timeout=600)
    plugin_out, plugin_err = plugin.communicate(timeout=600)
    assert cli.returncode == 0, cli_err
    assert "wrote the leaderboard of 10 episodes" in cli_out
    on_ray = load_records(tmp_path / "ray")
    assert len(local) == 10 and all(r.status == "ok" for r in local)
    assert [_strip(r) for r in on_ray] == [_strip(r) for r in local]
    # and so is every number on the track's page
    assert (tmp_path / "ray" / "wall-1-low.md").read_text() == (tmp_path / "local" / "wall-1-low.md").read_text()
    assert plugin.returncode == 0 and "1 passed" in plugin_out, plugin_out + plugin_err
    scored = load_records(tmp_path / "plugin")
    assert [_strip(r) for r in scored] == [_strip(r) for r in local if r.low == "shortest-path"]


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_nothing_is_lost_or_counted_twice(tmp_path, ray_cluster):
    marker, calls = tmp_path / "died", tmp_path / "calls.txt"
    dies_once = AgentSpec("dies-once", "low", DiesOnce, kwargs={"marker": str(marker)})
    raises = AgentSpec("raises", "low", Raises, kwargs={"calls": str(calls)})
    tasks = plan([TINY], [dies_once, raises])
    store_path = tmp_path / "records.jsonl"
    records = evaluate(tasks, ResultStore(store_path), batch_size=2, progress=False, backend="ray", retries=2)
    assert marker.exists()  # a worker did die, mid-batch
    assert [r.key for r in records] == [(TINY.name, r.high, r.low, t.seed, t.episode) for r, t in zip(records, tasks)]
    lines = [json.loads(line) for line in store_path.read_text().splitlines()]
    assert len(lines) == len(tasks) and len({row["key"] for row in lines}) == len(tasks)  # each episode once
    by = {}
    for r in records:
        by.setdefault(r.low, []).append(r)
    assert len(by["dies-once"]) == 4 and all(r.status == "ok" for r in by["dies-once"])
    # an agent that raises is a failed record, not a retry: one call per episode
    assert all(r.status == "failed" and "act() raised RuntimeError: boom" in r.error for r in by["raises"])
    assert calls.read_text().count("act") == 4
    # what the retry scored is what one process scores (the marker is there: nobody dies now)
    alone = evaluate(plan([TINY], [dies_once]), None, workers=1, progress=False)
    assert [_strip(r) for r in by["dies-once"]] == [_strip(r) for r in alone]
    # resuming runs nothing
    seen = []
    evaluate(tasks, ResultStore(store_path), progress=False, backend="ray", on_record=lambda k, r: seen.append(k))
    assert seen == []


@pytest.mark.slow
def test_a_worker_that_always_dies_costs_only_its_own_episode(tmp_path, ray_cluster):
    tasks = plan([TINY.shortened(1)], [AgentSpec("always-dies", "low", AlwaysDies), agent_spec("low", "shortest-path")])
    records = evaluate(tasks, ResultStore(tmp_path / "r.jsonl"), batch_size=2, progress=False, backend="ray",
                       retries=0)
    assert len(records) == len(tasks) == 4
    dead = [r for r in records if r.low == "always-dies"]
    # the agent runs in a process of its own inside the Ray task: that process is the one that dies
    assert all(r.status == "failed" and "process running it died 1 times" in r.error for r in dead)
    assert all(r.status == "ok" for r in records if r.low == "shortest-path")


def _learned_agent(tmp_path: Path) -> AgentSpec:
    """An (untrained) TD3 policy registered as a baseline: a learned agent with weights and a manifest."""
    from stable_baselines3 import TD3

    from trajslam_bench.bench.register import register_checkpoint
    from trajslam_bench.envs import LowLevelEnv
    from trajslam_bench.registry import load_baseline_manifest

    model = TD3("MultiInputPolicy", LowLevelEnv(n_trajectories=2), buffer_size=10, seed=3, device="cpu")
    model.save(tmp_path / "td3.zip")
    manifest_path = register_checkpoint("tiny-td3", "low", tmp_path / "td3.zip", out=tmp_path / "baselines")
    m = load_baseline_manifest(manifest_path)
    return AgentSpec("tiny-td3", "low", "trajslam_bench.agents.sb3_policy:SB3Policy", learned=True,
                     weights=m["_weights_path"], manifest=m, version=m["sha256"][:12], source="baseline test",
                     kwargs={"weights": m["_weights_path"], "manifest": str(manifest_path)})


@pytest.mark.slow
def test_learned_weights_are_shipped_once_and_score_the_same(tmp_path, ray_cluster, monkeypatch):
    import ray

    from trajslam_bench.bench import ray_backend

    spec = _learned_agent(tmp_path)
    track = TINY.shortened(1)
    # the workers build the agent from the shipped bytes: its folder is gone while they do
    ref = ray_backend.ship_agent(ray, spec)
    folder = Path(spec.weights).parent
    folder.rename(tmp_path / "away")
    try:
        shipped = ray.get(ray.remote(ray_backend._score).remote(
            track, spec, [(12, 0)], agent_spec("high", track.partner), ref, None, ray_backend.code_fingerprint()))
    finally:
        (tmp_path / "away").rename(folder)
    assert shipped[0].status == "ok", shipped[0].error
    puts = []
    real_put = ray.put
    monkeypatch.setattr(ray, "put", lambda value, **kw: puts.append(value) or real_put(value, **kw))
    on_ray = evaluate(plan([track], [spec]), None, batch_size=1, progress=False, backend="ray")
    assert len(puts) == 1 and set(puts[0]["files"]) == {spec.weights, spec.kwargs["manifest"]}  # once for 2 tasks
    local = evaluate(plan([track], [spec]), None, workers=1, progress=False)
    assert all(r.status == "ok" for r in on_ray)
    assert [_strip(r) for r in on_ray] == [_strip(r) for r in local]
    assert _strip(shipped[0]) == _strip(local[0])


@pytest.mark.slow
def test_run_scores_through_the_harness_on_ray(tmp_path, ray_cluster):
    config = EpisodeConfig(scenario="wall-1", n_trajectories=2)
    local, high = run_scenario(config, None, "random", [12, 98], 2, progress=False)
    on_ray, _ = run_scenario(config, None, "random", [12, 98], 2, json_path=str(tmp_path / "run.json"),
                             progress=False, backend="ray")
    assert high == "frontier" and [_strip(r) for r in on_ray] == [_strip(r) for r in local]
    saved = json.loads((tmp_path / "run.json").read_text())
    assert [_strip(r) for r in saved["episodes"]] == [_strip(r) for r in local] and saved["high"] == ["frontier"] * 4
    with pytest.raises(ValueError, match="--trace needs the local backend"):
        run_scenario(config, None, "random", [12], 1, trace_dir=str(tmp_path / "t"), backend="ray")


@pytest.mark.slow
def test_a_two_seed_training_sweep_runs_on_ray_with_the_local_numbers(tmp_path, ray_cluster):
    from trajslam_bench.training import TrainConfig
    from trajslam_bench.training.curves import read_csv
    from trajslam_bench.training.sweep import sweep

    tiny = dict(learning_starts_episodes=1, batch_size=8, eval_every=4, eval_episodes=1, checkpoint_every=4,
                features_dim=16, net_arch=(16,), env_kwargs={"n_trajectories": 2}, n_envs=1)
    config = TrainConfig("low", "landmarks-15", 6, str(tmp_path / "ray"), **tiny)
    result = sweep(config, [1, 2], backend="ray")
    assert sorted(result.runs) == [1, 2]
    for seed, run in result.runs.items():
        manifest = json.loads(run.manifest.read_text())
        assert run.out == tmp_path / "ray" / f"seed-{seed}" and manifest["seed"] == seed and manifest["steps"] == 6
        assert f"--seed {seed}" in manifest["command"] and (run.out / "learning_curve.png").exists()
    summary = read_csv(result.summary_csv)
    assert list(summary["step"]) == [4, 6] and result.curve.exists()
    assert json.loads(result.summary_json.read_text())["seeds"] == [1, 2]
    # the same run on this process, without Ray: the same training, number for number
    local = sweep(TrainConfig("low", "landmarks-15", 6, str(tmp_path / "local"), **tiny), [2], progress=False)
    drop = ("wall_time_s",)
    for name in ("progress.csv", "eval.csv"):
        a, b = read_csv(result.runs[2].out / name), read_csv(local.runs[2].out / name)
        assert {k: list(v) for k, v in a.items() if k not in drop} == {k: list(v) for k, v in b.items() if k not in drop}
    # a finished sweep resumed is read back, not trained again
    again = sweep(config, [1, 2], backend="ray", resume=True)
    assert {s: r.wall_time_s for s, r in again.runs.items()} == {s: json.loads(r.manifest.read_text())["wall_time_s"]
                                                                  for s, r in result.runs.items()}
    with pytest.raises(ValueError, match="repeated seeds"):
        sweep(config, [1, 1])
