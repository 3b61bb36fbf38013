"""Shared fixtures: real MuJoCo worlds, built once per test session where they are read-only."""

from __future__ import annotations

from pathlib import Path

import pytest

from trajslam_bench import registry
from trajslam_bench.world import World


@pytest.fixture(autouse=True)
def _isolated_registry():
    """Agents a test registers stay in that test (the registry is process-wide)."""
    registry.agent_specs()
    saved = dict(registry._SPECS)
    yield
    registry._SPECS.clear()
    registry._SPECS.update(saved)


@pytest.fixture
def open_world() -> World:
    """A reset world with no walls near the start, noiseless sensors (exact checks)."""
    world = World("landmarks-15", noise="noiseless")
    world.reset(seed=12)
    return world


@pytest.fixture
def walls_world() -> World:
    """The 15-walls scenario at test seed 12 with the thesis noise."""
    world = World("walls-15")
    world.reset(seed=12)
    return world


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    """``-n N`` / ``-n auto`` hand out whole test files (``--dist loadfile``) unless ``--dist`` says otherwise.

    A file's module-scoped fixtures (trained agents, a Ray instance, recorded episodes) are
    then built once, by the one worker that runs the file, instead of once per worker. The
    choice is made here rather than in ``addopts``: a ``--dist`` there would make
    pytest-benchmark believe xdist is on in every run, and disable the speed benchmarks.
    """
    if getattr(config.option, "numprocesses", None) and getattr(config.option, "dist", "no") == "no":
        config.option.dist = "loadfile"


def pytest_ignore_collect(collection_path, config):
    """The speed benchmarks run only when asked (``--benchmark-enable`` or ``--benchmark-only``).

    Their bodies are long runs that assert nothing a test does not; with pytest-benchmark
    disabled (the default here) they would run once each and time nothing.
    """
    if collection_path.name == "benchmarks" and collection_path.parent == Path(__file__).parent:
        asked = config.getoption("benchmark_enable", False) or config.getoption("benchmark_only", False)
        return None if asked else True
    return None
