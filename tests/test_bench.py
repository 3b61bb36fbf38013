"""The benchmark: registry, tracks, harness (failure isolation, pool, resume), leaderboard, plugins."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from trajslam_bench.agents import Agent, make_agent
from trajslam_bench.bench import (ResultStore, Track, WorkerPool, evaluate, get_track, plan, run_episode,
                                   write_leaderboard)
from trajslam_bench.bench.leaderboard import load_records, make_manifest
from trajslam_bench.registry import AgentSpec, RegistryError, agent_spec, agent_specs, register_agent

TINY = Track("tiny-low", 1, "wall-1", "low", "nearest-landmark", ("rmse_landmarks", "rmse_position"), False,
             seeds=(12, 98), episodes=2, config={"n_trajectories": 2}, description="two short episodes per seed")


def _env() -> dict:
    # a pytest started here is a session of its own, not an xdist worker (pytest-benchmark reads
    # PYTEST_XDIST_WORKER and would stop timing)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_XDIST_")}
    return {**env, "PYTHONPATH": os.pathsep.join(sys.path), "COLUMNS": "250"}


class Flaky(Agent):
    """A low-level agent that misbehaves on purpose: ``mode`` says how, ``when`` on which call."""

    level = "low"

    def __init__(self, mode: str = "raise", when: int = 1) -> None:
        super().__init__()
        self.mode, self.when, self.calls = mode, when, 0

    def act(self, observation, context=None):
        self.calls += 1
        if self.calls >= self.when:
            if self.mode == "raise":
                raise RuntimeError("boom")
            if self.mode == "nan":
                return np.array([np.nan, 0.0, 0.0])
            if self.mode == "shape":
                return np.zeros(2)
            if self.mode == "die":
                os._exit(3)
        return np.zeros(3)


def test_builtins_have_metadata_and_errors_name_the_agent():
    names = {(s.level, s.name) for s in agent_specs()}
    assert {("high", "random"), ("high", "nearest-landmark"), ("high", "frontier"), ("low", "random"),
            ("low", "shortest-path"), ("low", "greedy-uncertainty")} <= names
    assert agent_spec("high", "nearest-landmark").privileged and not agent_spec("high", "frontier").privileged
    with pytest.raises(RegistryError, match="unknown low-level agent 'teleport'.*shortest-path"):
        make_agent("low", "teleport")
    with pytest.raises(RegistryError, match="two low-level agents named 'shortest-path'"):
        register_agent("low", "shortest-path", Flaky)
    with pytest.raises(RegistryError, match="level must be"):
        register_agent("middle", "x", Flaky)


def test_decorator_registers_user_agents():
    @register_agent("low", "test-straight", description="straight, registered by a test")
    class Straight(Agent):
        level = "low"

        def act(self, observation, context=None):
            return np.zeros(3)

    spec = agent_spec("low", "test-straight")
    assert spec.source == "user" and spec.description.startswith("straight")
    agent = make_agent("low", "test-straight")
    assert isinstance(agent, Straight) and agent.name == "test-straight"
    register_agent("high", "wrong-level", Straight)
    with pytest.raises(RegistryError, match="registered at the high level but builds a low-level agent"):
        make_agent("high", "wrong-level")


def test_tracks_cover_the_thesis_and_harder_arenas():
    for name, thesis in (("landmarks-30-low", "Table 5.4"), ("landmarks-15-high", "Table 5.5"),
                         ("wall-1-low", "Table 5.6"), ("wall-1-high", "Table 5.7")):
        assert get_track(name).thesis == thesis
    for scenario in ("walls-5", "walls-15", "maze"):
        assert get_track(f"{scenario}-low").level == "low" and get_track(f"{scenario}-high").level == "high"
    t = get_track("wall-1-low")
    assert t.seeds == (12, 1111, 98, 4321, 123) and t.episodes == 20 and t.partner == "nearest-landmark"
    with pytest.raises(KeyError, match="unknown track 'nope'"):
        get_track("nope")


@pytest.mark.slow
def test_failing_agents_are_recorded_and_the_others_still_run(tmp_path):
    specs = [AgentSpec(f"flaky-{m}", "low", Flaky, kwargs={"mode": m, "when": 2}) for m in ("raise", "nan", "shape")]
    specs.append(agent_spec("low", "shortest-path"))
    store = ResultStore(tmp_path / "records.jsonl")
    records = evaluate(plan([TINY], specs), store, workers=1, progress=False)
    by = {}
    for r in records:
        by.setdefault(r.low, []).append(r)
    assert all(r.status == "ok" for r in by["shortest-path"]) and len(by["shortest-path"]) == 4
    messages = {"flaky-raise": "act() raised RuntimeError: boom", "flaky-nan": "non-finite action",
                "flaky-shape": "shape (2,); a low-level action is (3,)"}
    for name, message in messages.items():
        assert len(by[name]) == 4 and all(r.status == "failed" for r in by[name])
        assert all(message in r.error and repr(name) in r.error for r in by[name]), by[name][0].error
    # the failures are stored too, so a resumed run does not redo them
    assert len(ResultStore(tmp_path / "records.jsonl")) == 16


@pytest.mark.slow
def test_pool_equals_one_process_and_resume_reruns_nothing(tmp_path):
    tasks = plan([TINY], ["random", "shortest-path"])
    solo = evaluate(tasks, None, workers=1, progress=False)
    store_path = tmp_path / "records.jsonl"
    first = evaluate(tasks[:3], ResultStore(store_path), workers=2, progress=False)  # "interrupted" after 3
    assert len(first) == 3
    seen = []
    pooled = evaluate(tasks, ResultStore(store_path), workers=2, progress=False, on_record=lambda k, r: seen.append(k))
    assert len(seen) == len(tasks) - 3  # only the unfinished ones ran
    strip = lambda r: {k: v for k, v in r.as_dict().items() if k not in ("wall_time_s", "timings_s")}  # noqa: E731
    assert [strip(r) for r in pooled] == [strip(r) for r in solo]
    # a record is the same as running that episode by hand
    t = tasks[5]
    again = run_episode(TINY.episode_config(), *TINY.pair(t.agent.name), t.seed, t.episode, track=TINY.name)
    assert strip(again) == strip(pooled[5])


@pytest.mark.slow  # runs episodes in worker processes or trains
def test_a_dying_worker_costs_only_its_batch(tmp_path):
    dying = AgentSpec("dies", "low", Flaky, kwargs={"mode": "die", "when": 1})
    tasks = plan([TINY.shortened(1)], [dying, agent_spec("low", "shortest-path")])
    records = evaluate(tasks, ResultStore(tmp_path / "r.jsonl"), workers=2, batch_size=1, progress=False, retries=1)
    assert len(records) == len(tasks)
    by = {r.low: [] for r in records}
    for r in records:
        by[r.low].append(r)
    # the agent runs in a process of its own, under its worker: that process is the one that dies
    assert all(r.status == "failed" and "process running it died 2 times" in r.error for r in by["dies"])
    assert all(r.status == "ok" for r in by["shortest-path"]), [r.error for r in by["shortest-path"]]


@pytest.mark.slow
def test_leaderboard_is_generated_and_regenerates_identically(tmp_path):
    specs = [agent_spec("low", "random"), agent_spec("low", "shortest-path")]
    records = evaluate(plan([TINY], specs), None, workers=1, progress=False)
    manifest = make_manifest([TINY], specs)
    assert manifest.observation_fingerprint["low"] and manifest.episode_config["tiny-low"]["n_trajectories"] == 2
    out_a, out_b = tmp_path / "a", tmp_path / "b"
    write_leaderboard(out_a, [TINY], records, manifest, pictures=False, specs=specs)
    write_leaderboard(out_b, [TINY], records, manifest, pictures=False, specs=specs)
    for name in ("tiny-low.md", "README.md", "records.csv", "records.json.gz"):
        assert (out_a / name).read_bytes() == (out_b / name).read_bytes(), name
    page = (out_a / "tiny-low.md").read_text()
    assert "`random`" in page and "`shortest-path`" in page and "| 12 | 98 |" in page and "95% CI" in page
    assert (out_a / "plots" / "tiny-low.png").stat().st_size > 1000
    rows = load_records(out_a)
    assert len(rows) == 8 and {r["low"] for r in rows} == {"random", "shortest-path"}
    pd = pytest.importorskip("pandas")
    table = pd.read_csv(out_a / "records.csv")  # one tidy row per episode, whatever the track's level
    assert list(table.columns[:3]) == ["agent", "partner", "level"] and len(table) == 8
    assert (table["agent"] == table["low"]).all() and (table["partner"] == "nearest-landmark").all()
    assert set(table["level"]) == {"low"} and set(table["agent"]) == {"random", "shortest-path"}


@pytest.mark.slow  # two episodes
def test_a_held_out_leaderboard_runs_on_other_seeds_and_its_pages_follow_them(tmp_path):
    from trajslam_bench.bench.leaderboard import run_leaderboard
    from trajslam_bench.cli import build_parser

    assert build_parser().parse_args(["leaderboard", "--seeds", "7,8"]).seeds == [7, 8]
    with pytest.raises(ValueError, match="distinct"):
        get_track("wall-1-low").on_seeds([7, 7])
    records = run_leaderboard(["wall-1-low"], ["shortest-path"], episodes=1, out=tmp_path / "lb", workers=1,
                              pictures=False, progress=False, seeds=[7, 8])
    assert sorted(r.seed for r in records) == [7, 8] and all(r.status == "ok" for r in records)
    page = (tmp_path / "lb" / "wall-1-low.md").read_text()
    assert "| 7 | 8 |" in page and "| 12 |" not in page
    assert "held-out seeds 7, 8 (none of them a test seed)" in (tmp_path / "lb" / "README.md").read_text()


def test_the_run_manifest_names_the_shipped_weights_relative_to_the_package():
    manifest = make_manifest([TINY], [agent_spec("low", "td3"), agent_spec("low", "random")])
    td3, rand = manifest.agents
    assert td3["source"] == "baseline trajslam_bench/baselines/td3-low"
    assert td3["weights"] == "trajslam_bench/baselines/td3-low/model.zip"
    assert rand["source"] == "built-in" and rand["weights"] is None


def test_the_readmes_leaderboard_table_is_the_committed_pages():
    root = Path(__file__).resolve().parents[1]

    def table(text: str) -> list[str]:
        lines = text.splitlines()
        start = next(i for i, line in enumerate(lines) if line.startswith("| rank | agent | 12 |"))
        end = next(i for i in range(start, len(lines) + 1) if i == len(lines) or not lines[i].startswith("|"))
        return lines[start:end]

    quoted = table((root / "README.md").read_text(encoding="utf-8"))
    assert quoted == table((root / "leaderboard" / "wall-1-low.md").read_text(encoding="utf-8"))


def test_tidy_rows_name_the_agent_of_either_level():
    from trajslam_bench.bench.records import columns, tidy_row, trajectory_rows

    record = {"track": "wall-1-high", "scenario": "wall-1", "high": "frontier", "low": "shortest-path", "seed": 12,
              "episode": 0, "episode_seed": 12, "coverage": 50.0, "timings_s": {"filter": 1.0},
              "per_trajectory": [{"index": 0, "rmse_position": 0.02, "collided": False,
                                  "predicted_collision": {"collides": True, "index": 3, "point": [0.5, -0.25],
                                                          "cause": "unknown", "clearance": 0.0}},
                                 {"index": 1, "rmse_position": 0.03, "collided": True, "predicted_collision": None}]}
    row = tidy_row(record, "high")
    assert (row["agent"], row["partner"], row["level"]) == ("frontier", "shortest-path", "high")
    assert "per_trajectory" not in row and "timings_s" not in row and row["high"] == "frontier"
    assert tidy_row(record, "low")["agent"] == "shortest-path"
    with pytest.raises(ValueError, match="level"):
        tidy_row(record, "middle")
    per = trajectory_rows(record, "high")
    assert [t["trajectory"] for t in per] == [0, 1] and per[0]["agent"] == "frontier"
    assert (per[0]["predicted_x"], per[0]["predicted_y"], per[0]["predicted_cause"]) == (0.5, -0.25, "unknown")
    assert per[1]["predicted_collides"] is None and per[1]["collided"] is True
    assert columns([{"b": 1, "a": 2}, {"a": 3}], ("a",)) == {"a": [2, 3], "b": [1, None]}


PLUGIN = '''
import numpy as np
from trajslam_bench.agents import Agent


class Straighter(Agent):
    """Goes straight, from a separately installed package."""

    level = "low"
    name = "plugin-straight"

    def act(self, observation, context=None):
        return np.zeros(3)
'''


def _fake_install(site: Path, dist: str, module: str, code: str, entry: str) -> None:
    """What pip leaves behind: the module and a dist-info with an entry point."""
    (site / f"{module}.py").write_text(textwrap.dedent(code))
    info = site / f"{dist}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[trajslam_bench.agents]\n{entry}\n")


@pytest.mark.slow
def test_a_plugin_package_is_listed_scored_and_ranked(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    _fake_install(site, "my-agents", "my_agents", PLUGIN, "straighter = my_agents:Straighter")
    _fake_install(site, "broken-agents", "broken_agents", "raise ImportError('no such thing')",
                  "broken = broken_agents:Nothing")
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join([str(site), env["PYTHONPATH"]])
    listing = subprocess.run([sys.executable, "-m", "trajslam_bench.cli", "agents", "--level", "low"], env=env,
                             capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert listing.returncode == 0, listing.stderr
    assert "plugin-straight" in listing.stdout and "plugin my-agents" in listing.stdout
    assert "broken-agents" in listing.stderr  # a warning naming the distribution; the others still load
    assert "greedy-uncertainty" in listing.stdout
    out = tmp_path / "lb"
    run = subprocess.run([sys.executable, "-m", "trajslam_bench.cli", "leaderboard", "--tracks", "wall-1-low",
                          "--agents", "plugin-straight,random", "--episodes", "1", "--no-pictures", "--quiet",
                          "--out", str(out)], env=env, capture_output=True, text=True, cwd=tmp_path, timeout=900)
    assert run.returncode == 0, run.stderr
    page = (out / "wall-1-low.md").read_text()
    ranks = [line for line in page.splitlines() if line.startswith("| 1 |") or line.startswith("| 2 |")]
    assert len(ranks) == 2 and any("`plugin-straight`" in r for r in ranks)
    # its straight line is the same agent as the built-in shortest path: same scores
    records = load_records(out)
    assert sum(r["low"] == "plugin-straight" and r["status"] == "ok" for r in records) == 5


@pytest.mark.slow
def test_a_worker_pool_serves_one_run_after_another(tmp_path):
    tasks = plan([TINY.shortened(1)], ["random", "shortest-path"])
    solo = evaluate(tasks, None, workers=1, progress=False)
    strip = lambda r: {k: v for k, v in r.as_dict().items() if k not in ("wall_time_s", "timings_s")}  # noqa: E731
    with WorkerPool() as pool:
        # each call has one batch of each agent, so both workers run in both
        first = evaluate([tasks[1], tasks[2]], None, workers=2, progress=False, pool=pool)
        pids = pool.pids
        assert len(pids) == 2
        second = evaluate([tasks[0], tasks[3]], None, workers=2, progress=False, pool=pool)
        assert sorted(pool.pids) == sorted(pids)  # the same processes ran both calls
        assert [strip(r) for r in [second[0], *first, second[1]]] == [strip(r) for r in solo]
        # a worker killed by its (in-process) agent is replaced for the rest of its batch;
        # the worker this call did not need stays in the pool
        dying = AgentSpec("dies-in-worker", "low", Flaky, kwargs={"mode": "die", "when": 1}, privileged=True)
        died = evaluate(plan([TINY.shortened(1)], [dying]), None, workers=1, progress=False, pool=pool)
        assert len(died) == 2
        assert all(r.status == "failed" and "worker process running it died" in r.error for r in died)
        assert len(pool.pids) == 1 and pool.pids[0] in pids
        assert evaluate(tasks[:1], None, workers=2, progress=False, pool=pool)[0].status == "ok"
        # other settings, other workers
        kept = pool.pids
        again = evaluate(tasks[:1], None, workers=1, progress=False, isolation=False, pool=pool)
        assert [strip(r) for r in again] == [strip(r) for r in solo[:1]] and pool.pids != kept
        held = pool.pids
    assert pool.pids == []
    for pid in held:  # closing the pool ended its workers
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


@pytest.mark.slow
def test_pytest_benchmark_writes_a_leaderboard(tmp_path):
    out = tmp_path / "lb"
    run = subprocess.run([sys.executable, "-m", "pytest", "--benchmark", "--bench-tracks", "wall-1-low",
                          "--bench-agents", "random,shortest-path", "--bench-episodes", "1", "--bench-out", str(out),
                          "-p", "no:cacheprovider", "-q"], env=_env(), capture_output=True, text=True, cwd=tmp_path,
                         timeout=900)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "2 passed" in run.stdout
    assert (out / "wall-1-low.md").exists() and (out / "records.csv").exists()
    bench = json.loads((out / "pytest-benchmark.json").read_text())
    infos = {b["extra_info"]["agent"]: b["extra_info"] for b in bench["benchmarks"]}
    assert set(infos) == {"random", "shortest-path"} and all(i["episodes"] == 5 for i in infos.values())
    # the stack and the CPU that produced the numbers, in pytest-benchmark's JSON and the leaderboard's manifest
    from importlib.metadata import version

    env = bench["trajslam_bench"]["environment"]
    assert env["packages"]["pytest-benchmark"] == version("pytest-benchmark")
    assert env["packages"]["numpy"] == version("numpy") and env["cpu"]["numpy_dispatch"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["environment"]["packages"] == env["packages"]
    # -k selects as usual
    run = subprocess.run([sys.executable, "-m", "pytest", "--benchmark", "--bench-tracks", "wall-1-low",
                          "--bench-episodes", "1", "--bench-out", str(out), "-k", "shortest", "-q",
                          "-p", "no:cacheprovider"], env=_env(), capture_output=True, text=True, cwd=tmp_path,
                         timeout=900)
    assert run.returncode == 0 and "1 passed" in run.stdout and "deselected" in run.stdout, run.stdout


@pytest.mark.slow
def test_register_checks_the_model_and_the_registry_finds_it(tmp_path):
    from stable_baselines3 import TD3

    from trajslam_bench.agents.sb3_policy import CheckpointError
    from trajslam_bench.bench.register import register_checkpoint
    from trajslam_bench.envs import HighLevelEnv, LowLevelEnv

    env = LowLevelEnv(scenario="landmarks-15", n_trajectories=2)
    model = TD3("MultiInputPolicy", env, learning_starts=0, buffer_size=100, policy_kwargs={"net_arch": [16]},
                seed=0, device="cpu")
    model.save(tmp_path / "low.zip")
    with pytest.raises(CheckpointError, match="it is a low-level model"):
        register_checkpoint("mine", "high", tmp_path / "low.zip", out=tmp_path / "baselines")
    (tmp_path / "cut.zip").write_bytes((tmp_path / "low.zip").read_bytes()[:300])
    with pytest.raises(CheckpointError, match="cut.zip: not a Stable-Baselines3 checkpoint"):
        register_checkpoint("mine", "low", tmp_path / "cut.zip", out=tmp_path / "baselines")
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        register_checkpoint("mine", "low", tmp_path / "missing.zip", out=tmp_path / "baselines")
    manifest = register_checkpoint("mine", "low", tmp_path / "low.zip", out=tmp_path / "baselines")
    data = json.loads(manifest.read_text())
    assert data["level"] == "low" and data["weights"] == "model.zip" and len(data["observation_fingerprint"]) == 16
    with pytest.raises(ValueError, match="exists"):
        register_checkpoint("mine", "low", tmp_path / "low.zip", out=tmp_path / "baselines")
    # a fresh process sees it as a learned baseline and runs an episode with it
    env_vars = {**_env(), "TRAJSLAM_BENCH_BASELINES": str(tmp_path / "baselines")}
    code = ("from trajslam_bench.registry import agent_spec; from trajslam_bench.bench import run_episode;"
            "from trajslam_bench.envs import EpisodeConfig; s = agent_spec('low', 'mine');"
            "assert s.learned and len(s.version) == 12, s;"
            "r = run_episode(EpisodeConfig(scenario='landmarks-15', n_trajectories=2), 'random', 'mine', 12);"
            "print(r.status, r.trajectories)")
    out = subprocess.run([sys.executable, "-c", code], env=env_vars, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.split() == ["ok", "2"], out.stderr
    high = TD3("MultiInputPolicy", HighLevelEnv(scenario="landmarks-15", n_trajectories=2), buffer_size=10,
               policy_kwargs={"net_arch": [8]}, device="cpu")
    high.save(tmp_path / "high.zip")
    with pytest.raises(CheckpointError, match="high-level model"):
        register_checkpoint("mine2", "low", tmp_path / "high.zip", out=tmp_path / "baselines")


@pytest.mark.slow
def test_bootstrap_intervals_repeat_whatever_the_global_random_state():
    from trajslam_bench.bench import stats

    scores = {"a": np.random.default_rng(1).random((20, 5)), "b": np.random.default_rng(2).random((20, 5))}
    np.random.seed(123)
    first = stats.interval_estimates(scores)
    after = np.random.random()
    np.random.seed(123)
    np.random.random(17)  # a caller that drew from the global generator before
    again = stats.interval_estimates(scores)
    assert first == again and first["a"]["mean_ci"][0] < first["a"]["mean"] < first["a"]["mean_ci"][1]
    np.random.seed(123)
    stats.per_seed_intervals(scores["a"])
    assert np.random.random() == after  # the caller's global stream is left as it was
    np.random.random(5)
    assert np.array_equal(stats.per_seed_intervals(scores["a"]), stats.per_seed_intervals(scores["a"]))


def test_the_mean_and_the_interquartile_mean_are_rliables_bit_for_bit():
    from rliable import metrics

    from trajslam_bench.bench import stats

    rng = np.random.default_rng(5)
    shapes = [(1, 1), (2, 1), (3, 5), (20, 5), (7, 3), (100, 5)]
    for shape in shapes:
        for x in (rng.random(shape), rng.integers(0, 4, shape).astype(float), np.full(shape, 0.03)):
            assert stats.iqm(x) == float(metrics.aggregate_iqm(x)), shape  # ties and constants too
            assert stats.mean_of_means(x) == float(metrics.aggregate_mean(x)), shape
    assert np.isnan(stats.iqm(np.zeros((0, 5))))


@pytest.mark.slow  # rliable's own loop, the reference, takes seconds per matrix
def test_the_vectorised_bootstrap_gives_rliables_intervals_bit_for_bit():
    from rliable import library, metrics

    from trajslam_bench.bench import stats

    def rliable_intervals(scores, func):
        return stats._quiet(lambda: library.get_interval_estimates(
            scores, func, reps=stats.BOOTSTRAP_REPS, random_state=np.random.RandomState(0)))()

    rng = np.random.default_rng(11)
    # few and many episodes (numpy sums more than 8 numbers pairwise), one and five seeds, ties,
    # a failed episode's worst score, agents in a row drawing from one stream
    for n, m in ((2, 5), (20, 5), (150, 1)):
        scores = {f"agent-{i}": np.round(rng.random((n, m)) * 10.0 ** rng.uniform(-2, 2), int(rng.integers(2, 12)))
                  for i in range(3)}
        scores["agent-0"][0, 0] = stats.RMSE_CAP_M
        mine = stats.interval_estimates(scores)
        point, ci = rliable_intervals(scores, lambda x: np.array([metrics.aggregate_mean(x), metrics.aggregate_iqm(x)]))
        for k in scores:
            assert [mine[k]["mean"], mine[k]["iqm"]] == point[k].tolist(), (n, m, k)
            assert mine[k]["mean_ci"] + mine[k]["iqm_ci"] == [ci[k][0, 0], ci[k][1, 0], ci[k][0, 1], ci[k][1, 1]]
        per_seed = stats.per_seed_intervals(scores["agent-1"])
        expected = []
        stream = stats._quiet(lambda: [library.get_interval_estimates(
            {"x": scores["agent-1"][:, j:j + 1]}, lambda s: np.array([metrics.aggregate_mean(s)]),
            reps=stats.BOOTSTRAP_REPS, random_state=np.random.RandomState(0)) for j in range(m)])()
        for p, c in stream:
            expected.append([p["x"][0], c["x"][0, 0], c["x"][1, 0]])
        assert per_seed.tolist() == expected, (n, m)
