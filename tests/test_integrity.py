"""Issue 16: a leaderboard no agent can cheat, crash or poison.

Each probe of the issue is a test here: the harness records the misbehaving agent's episodes
as failed with the reason (or refuses it with a clear message), every other agent's records
are kept, and the run completes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from test_bench import TINY, Flaky, _env, _fake_install
from trajslam_bench.agents import Agent
from trajslam_bench.bench import ResultStore, evaluate, plan
from trajslam_bench.bench import stats
from trajslam_bench.bench.leaderboard import _table, load_records, track_rows
from trajslam_bench.bench.store import StoreError, StoreLocked
from trajslam_bench.registry import AgentSpec, RegistryError, agent_spec, register_agent
from trajslam_bench.seeding import agent_seed, episode_seed

ONE = TINY.shortened(1)  # two episodes per agent: one per seed


class OnlyGoodEpisodes(Agent):
    """Drives straight, but raises in every episode except the one it was told scores well."""

    level = "low"

    def __init__(self, keep: int = 0) -> None:
        super().__init__()
        self.keep, self.seed = keep, None

    def reset(self, seed=None):
        super().reset(seed)
        self.seed = seed

    def act(self, observation, context=None):
        if self.seed != self.keep:
            raise RuntimeError("this episode would score badly")
        return np.zeros(3)


@pytest.mark.slow
def test_failing_on_bad_episodes_ranks_below_finishing_them():
    honest = evaluate(plan([TINY], [agent_spec("low", "shortest-path")]), None, workers=1, progress=False)
    best = min(honest, key=lambda r: r.rmse_landmarks)
    keep = agent_seed(episode_seed(best.seed, best.episode), "low")
    cheat = AgentSpec("only-good", "low", OnlyGoodEpisodes, kwargs={"keep": keep})
    cheats = evaluate(plan([TINY], [cheat]), None, workers=1, progress=False)
    assert sum(r.status == "failed" for r in cheats) == 3 and "would score badly" in cheats[0].error + cheats[-1].error
    matrix, filled = stats.score_matrix(cheats, TINY.metric, TINY.seeds)
    assert matrix.shape == (2, 2) and filled == 3  # no seed dropped, nothing filled from the good episode
    assert np.count_nonzero(matrix == stats.RMSE_CAP_M) == 3 and best.rmse_landmarks in matrix
    rows = track_rows(TINY, honest + cheats, [agent_spec("low", "shortest-path"), cheat])
    assert [r.spec.name for r in rows] == ["shortest-path", "only-good"]
    assert rows[1].estimate["mean"] > 1.0  # the failures weigh in at the documented cap
    table = _table(TINY, rows)
    assert "failed (rate)" in table and "| 3 (75 %) |" in table and "0 (0 %)" in table
    assert f"{stats.RMSE_CAP_M:.4f}" in table  # the worst case is stated under the table


class Exits(Agent):
    level = "low"

    def act(self, observation, context=None):
        sys.exit(4)


class Hangs(Agent):
    level = "low"

    def act(self, observation, context=None):
        while True:
            time.sleep(0.05)


class ReadsTruth(Agent):
    """Declares itself unprivileged, then looks for the ground truth."""

    level = "low"

    def act(self, observation, context=None):
        if context is None or context.truth is not None:
            raise RuntimeError("the truth reached an unprivileged agent")
        context.sensing_location  # the planning helpers are still there  # noqa: B018
        context.predict_collision(np.array([context.pose[:2]]))
        return np.zeros(3)


@pytest.mark.slow
def test_exit_hang_and_os_exit_become_failed_records_with_one_worker():
    specs = [AgentSpec("exits", "low", Exits), AgentSpec("hangs", "low", Hangs),
             AgentSpec("dies", "low", Flaky, kwargs={"mode": "die"}), AgentSpec("peeks", "low", ReadsTruth),
             agent_spec("low", "shortest-path")]
    t0 = time.monotonic()
    records = evaluate(plan([ONE], specs), None, workers=1, progress=False, decision_timeout=2.0, retries=1)
    assert time.monotonic() - t0 < 120
    by = {}
    for r in records:
        by.setdefault(r.low, []).append(r)
    assert all(len(v) == 2 for v in by.values()) and len(by) == 5
    assert all(r.status == "failed" and "act() raised SystemExit: 4" in r.error for r in by["exits"])
    assert all(r.status == "failed" and "decision time limit of 2 s" in r.error for r in by["hangs"])
    assert all(r.status == "failed" and "died 2 times (last: exit code 3" in r.error for r in by["dies"])
    assert all(r.status == "ok" for r in by["peeks"] + by["shortest-path"]), by["peeks"][0].error


@pytest.mark.slow
def test_an_episode_time_limit_is_a_failure_too():
    records = evaluate(plan([ONE], [AgentSpec("hangs", "low", Hangs)]), None, workers=2, progress=False,
                       decision_timeout=None, episode_timeout=2.0)
    assert all(r.status == "failed" and "episode ran over its time limit of 2 s" in r.error for r in records)


ROGUES = '''
import os
import sys
import time

import numpy as np
from trajslam_bench.agents import Agent


class Exits(Agent):
    level = "low"
    name = "rogue-exit"

    def act(self, observation, context=None):
        sys.exit(4)


class Dies(Agent):
    level = "low"
    name = "rogue-die"

    def act(self, observation, context=None):
        os._exit(3)


class Hangs(Agent):
    level = "low"
    name = "rogue-hang"

    def act(self, observation, context=None):
        while True:
            time.sleep(0.05)
'''


@pytest.fixture()
def rogue_env(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    _fake_install(site, "rogue-agents", "rogue_agents", ROGUES,
                  "rogue-exit = rogue_agents:Exits\nrogue-die = rogue_agents:Dies\nrogue-hang = rogue_agents:Hangs")
    env = _env()
    env["PYTHONPATH"] = os.pathsep.join([str(site), env["PYTHONPATH"]])
    return env


@pytest.mark.slow
def test_a_leaderboard_with_exiting_and_dying_agents_completes(tmp_path, rogue_env):
    # the pool of two workers; one worker meets the same agents in
    # test_exit_hang_and_os_exit_become_failed_records_with_one_worker
    out, workers = tmp_path / "lb", "2"
    cmd = [sys.executable, "-m", "trajslam_bench.cli", "leaderboard", "--tracks", "wall-1-low", "--agents",
           "rogue-exit,rogue-die,shortest-path", "--episodes", "1", "--no-pictures", "--quiet", "--workers", workers,
           "--out", str(out)]
    run = subprocess.run(cmd, env=rogue_env, capture_output=True, text=True, cwd=tmp_path, timeout=900)
    assert run.returncode == 3, run.stderr
    assert "wrote the leaderboard of 15 episodes" in run.stdout and "(10 failed)" in run.stdout
    assert "low rogue-exit): 5 episode(s) failed" in run.stderr and "SystemExit: 4" in run.stderr
    assert "low rogue-die): 5 episode(s) failed" in run.stderr and "exit code 3" in run.stderr
    records = load_records(out)
    assert sum(r["low"] == "shortest-path" and r["status"] == "ok" for r in records) == 5
    page = (out / "wall-1-low.md").read_text()
    assert "| 5 (100 %) |" in page and page.splitlines()[6].startswith("| 1 | `shortest-path`")
    # a resumed run reads every record back, the failures included, and runs nothing
    again = subprocess.run(cmd, env=rogue_env, capture_output=True, text=True, cwd=tmp_path, timeout=900)
    assert again.returncode == 3 and len((out / ".cache" / "records.jsonl").read_text().splitlines()) == 15


def _children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc")
@pytest.mark.slow
def test_workers_end_when_the_leaderboard_is_killed(tmp_path, rogue_env):
    out = tmp_path / "lb"
    cmd = [sys.executable, "-m", "trajslam_bench.cli", "leaderboard", "--tracks", "wall-1-low", "--agents",
           "rogue-hang", "--episodes", "1", "--no-pictures", "--quiet", "--workers", "2", "--decision-timeout", "0",
           "--out", str(out)]
    proc = subprocess.Popen(cmd, env=rogue_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path,
                            start_new_session=True)
    try:
        deadline = time.time() + 120
        workers: list[int] = []
        while time.time() < deadline and not workers:
            workers = _children(proc.pid)  # one: the agent's episodes are one batch
            time.sleep(0.2)
        assert workers, "the worker did not start"
        time.sleep(3)  # they are inside the agent's endless act() now
        agents = [a for w in workers for a in _children(w)]  # the agent's own process, under its worker
        deadline = time.time() + 60
        while time.time() < deadline and not agents:
            time.sleep(0.2)
            agents = [a for w in workers for a in _children(w)]
        assert agents, "the agent's process did not start"
        workers += agents
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
        deadline = time.time() + 15
        while time.time() < deadline and any(Path(f"/proc/{w}").exists() and "Z" not in _state(w) for w in workers):
            time.sleep(0.2)
        assert not [w for w in workers if Path(f"/proc/{w}").exists() and "Z" not in _state(w)]
    finally:  # whatever failed above, leave no process of this test behind (the group is its session)
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(30)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return "Z"


def _store_with_records(path: Path) -> ResultStore:
    store = ResultStore(path)
    evaluate(plan([ONE], ["shortest-path"]), store, workers=1, progress=False)
    return store


@pytest.mark.slow  # runs episodes in worker processes or trains
def test_store_repairs_a_torn_line_and_reports_edits_and_conflicts(tmp_path):
    path = tmp_path / "records.jsonl"
    _store_with_records(path)
    lines = path.read_text().splitlines()
    assert len(lines) == 2
    # a last line cut mid-JSON is cut off before the next record is appended
    path.write_text(lines[0] + "\n" + lines[1][:40])
    store = ResultStore(path)
    assert len(store) == 1
    with pytest.warns(RuntimeWarning, match="cut its incomplete last line 2"):
        evaluate(plan([ONE], ["shortest-path"]), store, workers=1, progress=False)
    again = path.read_text().splitlines()
    assert len(again) == 2 and all(json.loads(line)["sha256"] for line in again)
    # a score edited by hand is not used: a warning names its line, the episode runs again
    row = json.loads(again[1])
    row["record"]["rmse_landmarks"] = 0.0
    path.write_text(again[0] + "\n" + json.dumps(row) + "\n")
    with pytest.warns(RuntimeWarning, match=r"altered line\(s\).*line\(s\) 2;"):
        store = ResultStore(path)
    assert len(store) == 1
    # two different records of one episode: an error naming both lines
    other = json.loads(again[0])
    other_line = json.loads(again[1])
    other_line["key"] = other["key"]
    from trajslam_bench.bench.store import _digest

    other_line["sha256"] = _digest(other_line["key"], other_line["record"])
    path.write_text(again[0] + "\n" + again[1] + "\n" + json.dumps(other_line) + "\n")
    with pytest.raises(StoreError, match="lines 1 and 3 hold different records"):
        ResultStore(path)


@pytest.mark.slow  # runs episodes in worker processes or trains
def test_a_second_writer_on_one_store_is_refused(tmp_path):
    path = tmp_path / "records.jsonl"
    first = ResultStore(path)
    first.acquire()
    with pytest.raises(StoreLocked, match=f"being written by process {os.getpid()}"):
        evaluate(plan([ONE], ["shortest-path"]), ResultStore(path), workers=1, progress=False)
    assert not path.exists()  # the refused run scored nothing
    first.release()
    assert len(evaluate(plan([ONE], ["shortest-path"]), ResultStore(path), workers=1, progress=False)) == 2


@pytest.mark.skipif("fork" not in __import__("multiprocessing").get_all_start_methods(), reason="needs fork")
def test_a_process_forked_by_the_writer_does_not_keep_the_store_locked(tmp_path):
    import multiprocessing as mp
    import time

    path = tmp_path / "records.jsonl"
    writer = ResultStore(path)
    writer.acquire()
    ctx = mp.get_context("fork")
    running = ctx.Event()

    def kept_worker():  # runs after the fork's handlers
        running.set()
        time.sleep(60)

    child = ctx.Process(target=kept_worker, daemon=True)
    child.start()
    try:
        assert running.wait(30)
        writer.release()
        other = ResultStore(path)
        other.acquire()  # refused with StoreLocked if the child still shared the lock
        other.release()
    finally:
        child.kill()
        child.join()


def test_a_replaced_agent_never_inherits_records_and_builtins_cannot_be_replaced():
    with pytest.raises(RegistryError, match="built-in agent cannot be replaced"):
        register_agent("low", "random", Flaky, overwrite=True)
    assert agent_spec("low", "random").source == "built-in"
    register_agent("low", "test-replaced", Flaky)
    with pytest.warns(RuntimeWarning, match="'test-replaced' from user was replaced"):
        register_agent("low", "test-replaced", Exits, overwrite=True)
    builtin = plan([ONE], ["random"])[0].key
    assert "[built-in]" in builtin
    lookalike = plan([ONE], [AgentSpec("random", "low", Flaky, source="plugin evil-agents")])[0].key
    assert lookalike != builtin and "[plugin evil-agents]" in lookalike


@pytest.mark.slow  # runs episodes in worker processes or trains
def test_fresh_empties_the_store_only_once_it_holds_the_lock(tmp_path):
    path = tmp_path / "records.jsonl"
    _store_with_records(path)
    holder = ResultStore(path)
    holder.acquire()
    fresh = ResultStore(path, fresh=True)
    assert len(fresh) == 0
    with pytest.raises(StoreLocked):
        fresh.acquire()
    assert len(path.read_text().splitlines()) == 2  # the running writer's records are untouched
    holder.release()
    evaluate(plan([ONE], ["shortest-path"]), fresh, workers=1, progress=False)
    assert len(path.read_text().splitlines()) == 2 and len(ResultStore(path)) == 2


def test_the_command_line_default_time_limit_is_the_harness_one():
    from trajslam_bench import cli
    from trajslam_bench.bench.harness import DECISION_TIMEOUT_S

    args = cli.build_parser().parse_args(["leaderboard"])
    assert args.decision_timeout == DECISION_TIMEOUT_S and args.episode_timeout == 0 and not args.trust_pickle
    args = cli.build_parser().parse_args(["leaderboard", "--decision-timeout", "5", "--trust-pickle"])
    assert args.decision_timeout == 5.0 and args.trust_pickle
