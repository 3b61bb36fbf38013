"""The tests ``pytest --benchmark`` collects: one per (track, agent of the track's level).

Not a test file of the suite's own tests; :mod:`trajslam_bench.bench.pytest_plugin`
points pytest here when ``--benchmark`` is given.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from trajslam_bench.bench.harness import WorkerPool, contenders, evaluate, plan
from trajslam_bench.bench.leaderboard import STORE_NAME
from trajslam_bench.bench.pytest_plugin import session_state
from trajslam_bench.bench.stats import interval_estimates, score_matrix
from trajslam_bench.bench.store import ResultStore
from trajslam_bench.bench.tracks import get_track, tracks


def _names(text: str | None) -> list[str] | None:
    return None if text is None else [n.strip() for n in text.split(",") if n.strip()]


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "bench_case" not in metafunc.fixturenames:
        return
    config = metafunc.config
    try:
        selected = [get_track(n) for n in (_names(config.getoption("bench_tracks")) or [t.name for t in tracks()])]
    except KeyError as exc:
        raise pytest.UsageError(f"--bench-tracks: {exc.args[0]}") from None
    episodes = config.getoption("bench_episodes")
    if episodes is not None:
        selected = [t.shortened(episodes) for t in selected]
    wanted = _names(config.getoption("bench_agents"))
    specs = contenders()
    if wanted is not None:
        unknown = sorted(set(wanted) - {s.name for s in specs})
        if unknown:
            raise pytest.UsageError(f"--bench-agents: unknown agent(s) {', '.join(unknown)}; known: "
                                    f"{', '.join(sorted({s.name for s in specs}))}")
    cases = [(t, s) for t in selected for s in specs if s.level == t.level and (wanted is None or s.name in wanted)]
    metafunc.parametrize("bench_case", cases, ids=[f"{t.name}/{s.name}" for t, s in cases])


@pytest.fixture(scope="session")
def bench_store(pytestconfig: pytest.Config) -> ResultStore:
    state = session_state(pytestconfig)
    if "store" not in state:
        path = Path(pytestconfig.getoption("bench_out")) / STORE_NAME
        # emptied only once this session holds the store's lock, never under another run
        state["store"] = ResultStore(path, fresh=bool(pytestconfig.getoption("bench_fresh")))
    return state["store"]


@pytest.fixture(scope="session")
def bench_backend(pytestconfig: pytest.Config):
    """The backend's keyword arguments of :func:`evaluate`: both backends run for the whole session.

    Locally one :class:`WorkerPool` serves every test, so a worker builds each track's
    episode and starts each agent's process once per session, not once per test.
    """
    backend = pytestconfig.getoption("bench_backend")
    if backend != "ray":
        with WorkerPool() as pool:
            yield {"backend": backend, "pool": pool}
        return
    from trajslam_bench.bench.ray_backend import ray_session

    with ray_session(pytestconfig.getoption("bench_ray_address"), pytestconfig.getoption("bench_workers")):
        yield {"backend": backend}


def test_track(benchmark, bench_case, bench_store, bench_backend, pytestconfig: pytest.Config) -> None:
    """Score one agent on one track; fails if any of its episodes failed."""
    track, spec = bench_case
    tasks = plan([track], [spec])
    workers = pytestconfig.getoption("bench_workers")
    records = benchmark.pedantic(evaluate, args=(tasks, bench_store), kwargs={"workers": workers, **bench_backend},
                                 rounds=1, iterations=1)
    session_state(pytestconfig)["ran"].append((track, spec))
    matrix, _ = score_matrix(records, track.metric, track.seeds)
    est = interval_estimates({spec.name: matrix})[spec.name]
    benchmark.extra_info.update(track=track.name, agent=spec.name, level=spec.level, metric=track.metric,
                                mean=est["mean"], mean_ci=est["mean_ci"], iqm=est["iqm"], episodes=len(records),
                                collisions=int(sum(r.collided for r in records if r.status == "ok")))
    failed = [r for r in records if r.status != "ok"]
    assert not failed, (f"{len(failed)} of {len(records)} episodes failed; first: seed {failed[0].seed} "
                        f"episode {failed[0].episode}: {failed[0].error}")
    assert np.isfinite(est["mean"]), f"no finite {track.metric} in {len(records)} episodes"
