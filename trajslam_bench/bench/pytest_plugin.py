"""``pytest --benchmark``: score the registered agents on the benchmark tracks with pytest.

Shipped as a ``pytest11`` entry point, so it works in any directory where trajslam-bench
is installed. With ``--benchmark`` pytest collects one test per (track, agent) instead of
the test suite (``-k``, ``-x``, ``--lf`` and reports work as usual); each test scores the
agent on the track through the benchmark harness (both cores, a progress bar, the
resumable store of the output folder) and fails when any of its episodes failed.
``--bench-backend ray`` runs the episodes as Ray tasks (one local Ray instance for the
whole session, or the cluster of ``--bench-ray-address`` / ``$RAY_ADDRESS``).
pytest-benchmark times each (track, agent) run; its JSON is written next to the scores
(``--benchmark-json`` overrides where). At the end the leaderboard of everything that ran
is written to ``--bench-out`` (``leaderboard/``).

Without ``--benchmark`` nothing changes: plain ``pytest`` runs the test suite alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol, cast

import pytest

SUITE = Path(__file__).with_name("benchmark_suite.py")


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("trajslam-bench", "trajslam-bench benchmark")
    group.addoption("--benchmark", action="store_true", dest="trajslam_benchmark",
                    help="score the registered agents on the benchmark tracks (one test per track and agent) "
                         "and write the leaderboard, instead of running the test suite")
    group.addoption("--bench-tracks", dest="bench_tracks", default=None, metavar="NAMES",
                    help="comma-separated tracks to score (default: all; see `trajslam-bench tracks`)")
    group.addoption("--bench-agents", dest="bench_agents", default=None, metavar="NAMES",
                    help="comma-separated agents to score (default: every registered agent)")
    group.addoption("--bench-episodes", dest="bench_episodes", type=int, default=None, metavar="K",
                    help="episodes per seed (default: each track's 20); shortened runs draw no episode pictures")
    group.addoption("--bench-out", dest="bench_out", default="leaderboard", metavar="DIR",
                    help="leaderboard folder (default: ./leaderboard); its .cache/ holds the resumable store")
    group.addoption("--bench-workers", dest="bench_workers", type=int, default=None, metavar="N",
                    help="worker processes (default: the CPUs available)")
    group.addoption("--bench-fresh", dest="bench_fresh", action="store_true",
                    help="ignore the stored results and score every episode again")
    group.addoption("--bench-backend", dest="bench_backend", choices=("local", "ray"), default="local",
                    help="where episodes run: local (a process pool; the default) or ray (Ray tasks on a local Ray "
                         "instance started once for the session, or on the cluster of --bench-ray-address)")
    group.addoption("--bench-ray-address", dest="bench_ray_address", default=None, metavar="ADDRESS",
                    help="the Ray cluster for --bench-backend ray (default: $RAY_ADDRESS)")


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    if not config.getoption("trajslam_benchmark", False):
        return
    episodes = config.getoption("bench_episodes")
    if episodes is not None and episodes < 1:
        raise pytest.UsageError(f"--bench-episodes must be >= 1, got {episodes}")
    backend = config.getoption("bench_backend")
    if config.getoption("bench_ray_address") is not None and backend != "ray":
        raise pytest.UsageError("--bench-ray-address needs --bench-backend ray")
    if backend == "ray":
        from trajslam_bench.bench.ray_backend import import_ray

        try:
            import_ray()
        except ImportError as exc:
            raise pytest.UsageError(f"--bench-backend ray: {exc}") from None
    config.args[:] = [str(SUITE)]  # the benchmark instead of the test suite
    # time the runs with pytest-benchmark even where addopts disable it
    config.option.benchmark_enable = True
    config.option.benchmark_disable = False
    if getattr(config.option, "benchmark_json", None) is None:
        out = Path(config.getoption("bench_out"))
        out.mkdir(parents=True, exist_ok=True)
        config.option.benchmark_json = benchmark_json_option(out / "pytest-benchmark.json")
    cast(_BenchConfig, config)._trajslam_bench = {"ran": []}


class _BenchConfig(Protocol):
    # the pytest config as this plugin extends it: the benchmark session's state rides on it
    _trajslam_bench: dict[str, Any]


def session_state(config: pytest.Config) -> dict[str, Any]:
    """The ``--bench`` session's state: ``"ran"``, the ``(track, spec)`` pairs scored, and
    ``"store"``, the session's :class:`~trajslam_bench.bench.store.ResultStore` once opened."""
    return cast(_BenchConfig, config)._trajslam_bench


def benchmark_json_option(path: Path):
    """``path`` as pytest-benchmark's ``--benchmark-json`` value for the installed version.

    pytest-benchmark up to 5.2 parses the option into an open binary file (and closes it
    after writing); from 5.3 on it takes a path and opens it itself.
    """
    from importlib.metadata import version

    from packaging.version import Version

    if Version(version("pytest-benchmark")) >= Version("5.3"):
        return Path(path)
    return open(path, "wb")  # noqa: SIM115 (pytest-benchmark closes it)


@pytest.hookimpl(optionalhook=True)
def pytest_benchmark_update_json(config: pytest.Config, benchmarks, output_json: dict) -> None:
    """Record the stack and the CPU that timed (and scored) the runs in pytest-benchmark's JSON."""
    if getattr(config, "_trajslam_bench", None) is None:
        return
    from trajslam_bench.fingerprint import environment_fingerprint

    output_json["trajslam_bench"] = {"environment": environment_fingerprint()}


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    state = getattr(session.config, "_trajslam_bench", None)
    if not state or not state["ran"]:
        return
    from trajslam_bench.bench.leaderboard import make_manifest, write_leaderboard

    tracks = list({t.name: t for t, _ in state["ran"]}.values())
    specs = list({(s.level, s.name): s for _, s in state["ran"]}.values())
    store = state["store"]
    records = [r for r in store.records() if any(r.track == t.name for t in tracks)]
    names = {s.name for s in specs}
    records = [r for r in records if (r.high if _level(tracks, r) == "high" else r.low) in names]
    out = Path(session.config.getoption("bench_out"))
    written = write_leaderboard(out, tracks, records, make_manifest(tracks, specs),
                                pictures=session.config.getoption("bench_episodes") is None, specs=specs)
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(f"trajslam-bench: wrote the leaderboard of {len(tracks)} tracks to {out}/ "
                            f"({len(written)} files)")


def _level(tracks, record) -> str:
    return next(t.level for t in tracks if t.name == record.track)
