"""Speed of the benchmark harness (pytest-benchmark).

Run: ``python -m pytest tests/benchmarks/test_speed_bench.py --benchmark-enable --benchmark-only``.

* ``harness overhead``: the same episodes through the bare protocol loop (one Episode,
  agents built once, :func:`run_protocol`) and through the harness in one process
  (:func:`evaluate` with ``workers=1``: task planning, the agent guard, records, the store).
* ``pool``: the same episodes on one worker, on two (both cores) and as Ray tasks on two CPUs.
"""

from __future__ import annotations

import pytest

from trajslam_bench.bench import ResultStore, Track, evaluate, plan, run_protocol
from trajslam_bench.envs import Episode

TRACK = Track("speed-low", 1, "wall-1", "low", "nearest-landmark", ("rmse_landmarks",), False,
              seeds=(12, 1111, 98, 4321), episodes=2, config={"n_trajectories": 4})


@pytest.mark.benchmark(group="harness overhead")
def test_bare_protocol_loop(benchmark):
    episode = Episode(TRACK.episode_config())
    benchmark.pedantic(run_protocol, args=(episode, "nearest-landmark", "shortest-path", TRACK.seeds, TRACK.episodes),
                       rounds=3, iterations=1, warmup_rounds=1)


@pytest.mark.benchmark(group="harness overhead")
def test_harness_one_process(benchmark, tmp_path):
    tasks = plan([TRACK], ["shortest-path"])
    counter = iter(range(100))
    benchmark.pedantic(lambda: evaluate(tasks, ResultStore(tmp_path / f"r{next(counter)}.jsonl"), workers=1,
                                        progress=False), rounds=3, iterations=1, warmup_rounds=1)


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.benchmark(group="pool")
def test_pool_workers(benchmark, tmp_path, workers):
    tasks = plan([TRACK.shortened(2)], ["shortest-path", "random"])
    counter = iter(range(100))
    benchmark.extra_info["episodes"] = len(tasks)
    benchmark.pedantic(lambda: evaluate(tasks, ResultStore(tmp_path / f"r{next(counter)}.jsonl"), workers=workers,
                                        batch_size=4, progress=False), rounds=2, iterations=1)


@pytest.mark.benchmark(group="pool")
def test_ray_two_cpus(benchmark, tmp_path):
    """The pool's episodes as Ray tasks on a local instance (started once, outside the timing)."""
    ray = pytest.importorskip("ray")
    tasks = plan([TRACK.shortened(2)], ["shortest-path", "random"])
    counter = iter(range(100))
    benchmark.extra_info["episodes"] = len(tasks)
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    try:
        benchmark.pedantic(lambda: evaluate(tasks, ResultStore(tmp_path / f"r{next(counter)}.jsonl"), batch_size=4,
                                            progress=False, backend="ray"), rounds=2, iterations=1, warmup_rounds=1)
    finally:
        ray.shutdown()
