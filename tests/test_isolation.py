"""An agent under test that is not privileged runs in a process of its own: it cannot find the truth.

A probe agent (a plugin-style spec, ``"module:attribute"`` in a folder on the import path)
looks for the ground truth everywhere an agent in the episode's process could: the context's
``truth``, every object ``gc`` knows of (an ``Episode``, ``World``, ``Arena`` or ``Truth``,
or an array equal to the true landmarks), the frames above its ``act`` and the module
globals of the harness and the environments. Unprivileged, it finds nothing; the same
agent registered privileged (which runs beside the episode) finds all of it, so the probe
does look where the truth would be.
"""

from __future__ import annotations

import json
import os
import pickle
import sys

import numpy as np
import pytest

from trajslam_bench.bench import evaluate, plan
from trajslam_bench.agents import Agent
from trajslam_bench.bench.agent_process import AgentFailure, Guarded, IsolatedAgent, isolable
from trajslam_bench.bench.harness import run_batch
from trajslam_bench.bench.tracks import Track
from trajslam_bench.envs.episode import Episode
from trajslam_bench.registry import AgentSpec, agent_spec
from trajslam_bench.seeding import episode_seed

TRACK = Track("probe-low", 1, "landmarks-15", "low", "nearest-landmark", ("rmse_landmarks", "rmse_position"), False,
              seeds=(12, 98), episodes=1, config={"n_trajectories": 2}, description="one short episode per seed")

PROBE = '''
import gc
import json
import os
import pickle
import sys

import numpy as np
from trajslam_bench.agents import Agent

TRUTH_TYPES = {"Episode", "World", "Arena", "Truth"}


def _arrays(obj):
    """The arrays a container or an object's attributes hold (arrays are not tracked by gc)."""
    if isinstance(obj, dict):
        values = list(obj.values())
    elif isinstance(obj, (list, tuple)):
        values = list(obj)
    else:
        try:
            values = list(vars(obj).values())
        except Exception:
            values = []
        values += [getattr(obj, k, None) for k in getattr(type(obj), "__slots__", ())]
    return [v for v in values if isinstance(v, np.ndarray)]


class Probe(Agent):
    """Looks for the ground truth, writes down what it found, and drives straight."""

    level = "low"

    def __init__(self, report: str, landmarks=()) -> None:
        super().__init__()
        self.report = report
        self.landmarks = [np.asarray(t, float) for t in landmarks]

    def act(self, observation, context=None):
        found = {"truth": context is not None and context.truth is not None}
        objects = gc.get_objects()
        found["objects"] = sorted({type(o).__name__ for o in objects if type(o).__name__ in TRUTH_TYPES})
        own = {id(t) for t in self.landmarks}  # the probe's own copies, to compare with
        found["landmark_arrays"] = sum(
            1 for o in objects for a in _arrays(o)
            if id(a) not in own and any(a.shape == t.shape and np.array_equal(a, t) for t in self.landmarks))
        frames, f = [], sys._getframe(1)
        while f is not None:
            held = [k for k, v in f.f_locals.items() if type(v).__name__ in TRUTH_TYPES]
            frames.append(f.f_code.co_name + (":" + ",".join(held) if held else ""))
            f = f.f_back
        found["frames_holding_truth"] = [s for s in frames if ":" in s]
        import trajslam_bench.bench.worker as worker
        import trajslam_bench.envs as envs

        found["harness_episodes"] = len(worker._EPISODES)
        modules = [m for name, m in list(sys.modules.items()) if name.startswith(envs.__name__)] + [worker]
        found["module_globals"] = sorted(
            f"{m.__name__}.{k}" for m in modules for k, v in vars(m).items()
            if type(v).__name__ in TRUTH_TYPES
            or (isinstance(v, dict) and any(type(x).__name__ in TRUTH_TYPES for x in v.values())))
        with open(self.report, "a") as out:
            out.write(json.dumps(found) + "\\n")
        return np.zeros(3)
'''


@pytest.fixture()
def probe_module(tmp_path, monkeypatch):
    (tmp_path / "truth_probe.py").write_text(PROBE)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    sys.modules.pop("truth_probe", None)


def _true_landmarks() -> list[list]:
    episode = Episode(TRACK.episode_config())
    out = []
    for seed in TRACK.seeds:
        episode.reset(episode_seed(seed, 0))
        out.append(episode.arena.landmarks.tolist())
    return out


def _probe(tmp_path, privileged: bool) -> tuple[list, list[dict]]:
    report = tmp_path / f"report-{privileged}.jsonl"
    spec = AgentSpec("truth-probe", "low", "truth_probe:Probe", privileged=privileged, source="plugin truth-probe",
                     kwargs={"report": str(report), "landmarks": _true_landmarks()})
    records = evaluate(plan([TRACK], [spec]), None, workers=1, progress=False)
    return records, [json.loads(line) for line in report.read_text().splitlines()]


@pytest.mark.slow
def test_an_unprivileged_agent_finds_no_truth_anywhere(probe_module):
    records, found = _probe(probe_module, privileged=False)
    assert [r.status for r in records] == ["ok", "ok"], records[0].error
    assert len(found) == sum(len(r.per_trajectory) for r in records) >= 2  # one report per decision
    for f in found:
        assert f == {"truth": False, "objects": [], "landmark_arrays": 0, "frames_holding_truth": [],
                     "harness_episodes": 0, "module_globals": []}


@pytest.mark.slow
def test_the_same_probe_registered_privileged_does_find_the_truth(probe_module):
    records, found = _probe(probe_module, privileged=True)
    assert [r.status for r in records] == ["ok", "ok"], records[0].error
    assert found and all(f["truth"] for f in found)
    # beside the episode, every other way in is open too: the probe looks in the right places
    assert all({"Episode", "World", "Arena"} <= set(f["objects"]) and f["landmark_arrays"] > 0 for f in found)
    # (the harness's episode cache may hold other tests' episodes too when the worker is this process)
    assert all(f["frames_holding_truth"] and f["harness_episodes"] >= 1 for f in found)
    assert all("trajslam_bench.bench.worker._EPISODES" in f["module_globals"] for f in found)


@pytest.mark.slow
def test_a_leaderboard_picture_runs_the_agent_as_a_score_does_so_it_finds_no_truth(probe_module):
    from trajslam_bench.bench.leaderboard import _episode_picture

    found = {}
    for privileged in (False, True):
        report = probe_module / f"picture-{privileged}.jsonl"
        spec = AgentSpec("truth-probe", "low", "truth_probe:Probe", privileged=privileged,
                         source="plugin truth-probe", kwargs={"report": str(report), "landmarks": _true_landmarks()})
        picture = probe_module / f"picture-{privileged}.png"
        _episode_picture(TRACK, spec, picture)
        assert picture.stat().st_size > 1000  # the episode's last frame
        found[privileged] = [json.loads(line) for line in report.read_text().splitlines()]
    assert found[False] and all(not f["truth"] and not f["objects"] and not f["landmark_arrays"]
                                and not f["frames_holding_truth"] for f in found[False])
    assert found[True] and all(f["truth"] and f["landmark_arrays"] > 0 for f in found[True])


@pytest.mark.slow
def test_isolated_and_in_process_agents_give_the_same_records_bit_for_bit():
    # frontier tries sensing locations (context.sensing_location: the scan, the clearance
    # map, the placement cache); greedy-uncertainty sweeps its candidates over the map
    # (context.predict_collision) and simulates the filter
    high = Track("probe-high", 1, "walls-15", "high", "shortest-path", ("rmse_landmarks", "rmse_position"), False,
                 seeds=(12, 98), episodes=1, config={"n_trajectories": 3}, description="")
    tasks = plan([high], [agent_spec("high", "frontier"), agent_spec("high", "random")])
    tasks += plan([TRACK], [agent_spec("low", "greedy-uncertainty"), agent_spec("low", "shortest-path")])
    isolated = [r for _, r in run_batch(tasks)]
    beside = [r for _, r in run_batch(tasks, isolation=False)]
    assert all(r.status == "ok" for r in isolated), [r.error for r in isolated]
    strip = ("wall_time_s", "timings_s")
    for a, b in zip(isolated, beside, strict=True):
        da, db = ({k: v for k, v in r.as_dict().items() if k not in strip} for r in (a, b))
        assert json.dumps(da, sort_keys=True) == json.dumps(db, sort_keys=True)


ODD = """
import numpy as np
from trajslam_bench.agents import Agent


class RaisesOnOddSeeds(Agent):
    level = "low"

    def reset(self, seed=None):
        super().reset(seed)
        self.seed = seed

    def act(self, observation, context=None):
        if self.seed % 2:
            raise RuntimeError("odd seed")
        return np.full(3, 0.25)
"""


@pytest.mark.slow
def test_an_agent_process_serves_every_episode_and_is_started_afresh_after_a_failure(probe_module):
    (probe_module / "odd_probe.py").write_text(ODD)
    agent = IsolatedAgent(AgentSpec("odd", "low", "odd_probe:RaisesOnOddSeeds"), timeout=30.0)
    try:
        first = agent._proc.pid
        assert first != os.getpid()
        agent.reset(2)
        np.testing.assert_array_equal(agent.act({}, None), np.full(3, 0.25))
        agent.reset(4)
        assert agent._proc.pid == first  # one process for the run, not one per episode
        agent.reset(5)
        with pytest.raises(AgentFailure, match="act\\(\\) raised RuntimeError: odd seed"):
            agent.act({}, None)
        assert agent._proc is None  # ended with the failure
        agent.reset(6)
        assert agent._proc.pid != first
        np.testing.assert_array_equal(agent.act({}, None), np.full(3, 0.25))
    finally:
        agent.close()


def _scattered_grid(seed: int):
    """A 3 m x 2 m grid with 1 % of its cells occupied at random and its last 0.5 m unknown."""
    from trajslam_bench.geometry import GridSpec

    rng = np.random.default_rng(seed)
    spec = GridSpec(0.0, 0.0, 0.01, 300, 200)
    grid = np.full(spec.shape, 255, np.uint8)
    grid[rng.random(spec.shape) < 0.01] = 0
    grid[:, 250:] = 127
    return spec, grid


def test_a_copy_of_a_clearance_map_queried_elsewhere_gives_its_box_back_to_the_same_numbers():
    from trajslam_bench.planning.collision import ClearanceMap

    spec, grid = _scattered_grid(3)
    here = ClearanceMap(grid, spec)
    here.clearance(np.array([[0.5, 0.5]]))
    there = pickle.loads(pickle.dumps(here))  # what the agent's process gets
    queries = np.array([[2.2, 1.5], [0.3, 1.8], [2.9, 0.1]])
    expected_occupied, expected_unknown = there.clearance(queries), there.unknown_clearance(queries)
    assert there.region != here.region
    here.cover(there.region)
    assert here.region == there.region
    np.testing.assert_array_equal(here._occupied, there._occupied)
    np.testing.assert_array_equal(here.clearance(queries), expected_occupied)
    np.testing.assert_array_equal(here.unknown_clearance(queries), expected_unknown)
    before = here.region
    here.cover([0, 0, 10**6, 5])  # outside the grid: ignored
    here.cover("nonsense")
    assert here.region == before


def test_an_agent_defined_in_the_running_script_is_not_isolated_and_says_so():
    main_agent = type("InMain", (Agent,), {"level": "low", "__module__": "__main__",
                                           "act": lambda self, observation, context=None: np.zeros(3)})
    with pytest.warns(RuntimeWarning, match="defined in __main__, so it runs beside the episode"):
        assert not isolable(AgentSpec("in-main-probe", "low", main_agent))
    assert isolable(AgentSpec("module-probe", "low", "truth_probe:Probe"))
    assert not isolable(AgentSpec("privileged-probe", "low", "truth_probe:Probe", privileged=True))


BAD_REPLIES = """
import numpy as np
from trajslam_bench.agents import Agent


class Returns(Agent):
    level = "low"

    def __init__(self, what="huge"):
        super().__init__()
        self.what = what

    def act(self, observation, context=None):
        return {"huge": np.zeros(10**6), "object": object(), "nan": np.array([np.nan, 0, 0])}[self.what]
"""


@pytest.mark.slow
@pytest.mark.parametrize("what,message", [("huge", r"action of shape \(1000000,\)"),
                                          ("object", "returned object, not a numeric array"),
                                          ("nan", "non-finite action")])
def test_an_isolated_agents_bad_actions_are_failures_naming_them(probe_module, what, message):
    (probe_module / "bad_replies.py").write_text(BAD_REPLIES)
    agent = Guarded(IsolatedAgent(AgentSpec("bad", "low", "bad_replies:Returns", kwargs={"what": what}), 30.0))
    try:
        agent.reset(1)
        with pytest.raises(AgentFailure, match=message):
            agent.act({}, None)
    finally:
        agent.inner.close()


GREEDY = """
import numpy as np
from trajslam_bench.agents import Agent


class Allocates(Agent):
    level = "low"

    def __init__(self, gib=6.0):
        super().__init__()
        self.gib = gib

    def act(self, observation, context=None):
        self.held = np.empty(int(self.gib * (1 << 30)), np.uint8)  # address space, never touched
        return np.zeros(3)
"""


@pytest.mark.slow
def test_an_agent_allocating_past_its_memory_cap_fails_its_episodes_and_the_run_completes(probe_module,
                                                                                           monkeypatch):
    from trajslam_bench.bench.agent_process import AGENT_MEMORY_ENV, MAX_MEMORY_BYTES, agent_memory_limit

    (probe_module / "greedy_probe.py").write_text(GREEDY)
    assert agent_memory_limit() == MAX_MEMORY_BYTES == 4 << 30
    # the default cap, in a process of its own: 6 GiB is refused there, not here
    agent = Guarded(IsolatedAgent(AgentSpec("greedy", "low", "greedy_probe:Allocates"), 30.0))
    try:
        agent.reset(1)
        with pytest.raises(AgentFailure, match="act\\(\\) raised MemoryError"):
            agent.act({}, None)
    finally:
        agent.inner.close()
    # a run's own cap, read by the workers from the environment; the other agent scores
    monkeypatch.setenv(AGENT_MEMORY_ENV, "1.5")
    assert agent_memory_limit() == int(1.5 * (1 << 30))
    specs = [AgentSpec("greedy-2", "low", "greedy_probe:Allocates", kwargs={"gib": 2.0}),
             AgentSpec("modest", "low", "greedy_probe:Allocates", kwargs={"gib": 0.25})]
    records = evaluate(plan([TRACK], specs), None, workers=1, progress=False)
    assert [r.status for r in records] == ["failed", "failed", "ok", "ok"], [r.error for r in records]
    assert all("MemoryError" in r.error for r in records[:2])
    monkeypatch.setenv(AGENT_MEMORY_ENV, "lots")
    with pytest.raises(ValueError, match="need a number of GiB"):
        agent_memory_limit()


def test_a_borrowed_clearance_map_gets_the_episode_maps_own_tables_computed_once_there():
    from trajslam_bench.bench.agent_process import _answer
    from trajslam_bench.planning.collision import BorrowedClearanceMap, ClearanceMap

    spec, grid = _scattered_grid(5)
    queries = np.array([[2.2, 1.5], [0.3, 1.8], [2.9, 0.1], [0.5, 0.5]])
    # the episode's map untouched, or queried before the agent; a wide first box, or one around the robot
    for first, around in ((None, None), (np.array([[0.5, 0.5]]), None), (None, (1.5, 1.0, 0.3))):
        in_place, episode = ClearanceMap(grid, spec, around=around), ClearanceMap(grid, spec, around=around)
        if first is not None:
            in_place.clearance(first)
            episode.clearance(first)
        computed = []
        real_compute = episode._compute

        def counted(*box, real=real_compute, computed=computed):
            computed.append(box)
            real(*box)

        episode._compute = counted  # type: ignore[method-assign]
        asked = []

        def fetch(request, box, episode=episode, asked=asked):
            asked.append(request)
            return _answer(episode, {"request": request, "box": box})

        borrowed = BorrowedClearanceMap(grid, spec, episode.horizon, episode.gap_px, episode.reach, episode.region,
                                        fetch, episode.around)
        # the agent's queries, and the episode's own after them, as if the agent had queried in place
        got = (borrowed.clearance(queries), borrowed.unknown_clearance(queries))
        want = (in_place.clearance(queries), in_place.unknown_clearance(queries))
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)
        assert episode.region == in_place.region == borrowed.region
        np.testing.assert_array_equal(episode.clearance(queries), want[0])
        assert len(computed) == 1 and asked == ["cover", "unknown"]  # once, by the episode's map
        with pytest.raises(ValueError, match="read-only"):
            episode.tables()[1][0, 0] = 1.0
        # after its decision the copy computes from its own grid, to the same numbers
        borrowed.release()
        far = np.array([[0.05, 0.05], [2.95, 1.95]])
        np.testing.assert_array_equal(borrowed.clearance(far), in_place.clearance(far))
        assert asked == ["cover", "unknown"]


@pytest.mark.parametrize("fields,message", [({"request": "cover", "box": [0, 0, 10**6, 5]}, "malformed box"),
                                            ({"request": "cover", "box": [0.5, 0, 10, 5]}, "malformed box"),
                                            ({"request": "cover", "box": "all"}, "malformed box"),
                                            ({"request": "truth"}, "unknown request"),
                                            ({"request": "unknown"}, "has none yet")])
def test_a_malformed_table_request_is_the_agents_failure_and_changes_nothing(fields, message):
    from trajslam_bench.bench.agent_process import _answer
    from trajslam_bench.geometry import GridSpec
    from trajslam_bench.planning.collision import ClearanceMap

    spec = GridSpec(0.0, 0.0, 0.01, 300, 200)
    cmap = ClearanceMap(np.full(spec.shape, 255, np.uint8), spec)
    with pytest.raises(AgentFailure, match=message):
        _answer(cmap, fields)
    assert cmap.region is None
    with pytest.raises(AgentFailure, match="without a clearance map"):
        _answer(None, {"request": "occupied"})


LIGHT = """
import sys

import numpy as np
from trajslam_bench.agents import Agent

HEAVY = ("trajslam_bench.bench.harness", "trajslam_bench.envs.episode", "trajslam_bench.estimation")


class Reports(Agent):
    level = "low"

    def act(self, observation, context=None):
        return np.array([float(name in sys.modules) for name in HEAVY])
"""


@pytest.mark.slow
def test_an_agents_process_imports_the_agent_not_the_harness(probe_module):
    (probe_module / "light_probe.py").write_text(LIGHT)
    agent = IsolatedAgent(AgentSpec("light", "low", "light_probe:Reports"), 30.0)
    try:
        agent.reset(1)
        np.testing.assert_array_equal(agent.act({}, None), np.zeros(3))
    finally:
        agent.close()


def test_the_agent_process_and_the_ray_workers_fingerprint_the_code_alike():
    from trajslam_bench.agent_host import code_fingerprint
    from trajslam_bench.bench.ray_backend import code_fingerprint as ray_fingerprint

    assert code_fingerprint() == ray_fingerprint() and len(code_fingerprint()) == 16
