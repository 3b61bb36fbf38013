"""Named, versioned scenarios: one module per layout, a registry that loads by name.

A scenario turns a seed into an :class:`~trajslam_bench.world.arena.Arena`. The built-in
ones reproduce the layouts of the thesis's experiments; users add their own without
touching the package, either with :func:`register` (a function ``rng -> Arena``) or by
passing the path of an MJCF arena file wherever a scenario name is expected (see
:mod:`trajslam_bench.world.user_arena` for the file's conventions)::

    from trajslam_bench.world import scenarios
    scenarios.register("my-room", my_build_function, version=1, description="...")
    scenarios.register_mjcf("my-maze", "path/to/maze.xml")
    scenarios.register_map("my-floor", "path/to/floor.yaml", scale=0.1)  # a ROS map_server map
"""

from __future__ import annotations

import importlib
from pathlib import Path
from collections.abc import Callable

import numpy as np

from trajslam_bench.seeding import TEST_SEEDS
from trajslam_bench.world.arena import Arena
from trajslam_bench.world.errors import ArenaError
from trajslam_bench.world.mixture import SEPARATOR, MixedScenario, mixture
from trajslam_bench.world.scenario import Scenario

__all__ = ["Scenario", "register", "register_mjcf", "register_map", "get_scenario", "scenario_names", "is_registered",
           "make_arena", "TEST_SEEDS"]


_BUILTIN_MODULES = ("fixed_sensing", "reward_compare", "landmarks", "walls", "maze")


_REGISTRY: dict[str, Scenario] = {}


def register(name: str, build: Callable[[np.random.Generator], Arena], *, version: int = 1,
             randomized: bool = True, description: str = "", overwrite: bool = False) -> Scenario:
    """Register a scenario under ``name`` and return it."""
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"scenario {name!r} is already registered")
    scenario = Scenario(name, build, version, randomized, description)
    _REGISTRY[name] = scenario
    return scenario


def register_mjcf(name: str, path: str | Path, *, version: int = 1, description: str = "",
                  overwrite: bool = False) -> Scenario:
    """Register the arena of an MJCF file (see :mod:`trajslam_bench.world.user_arena`)."""
    from trajslam_bench.world.user_arena import mjcf_scenario

    scenario = mjcf_scenario(path, name=name, version=version, description=description)
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"scenario {name!r} is already registered")
    _REGISTRY[name] = scenario
    return scenario


def register_map(name: str, path: str | Path, *, scale: float | None = None, version: int = 1,
                 description: str = "", overwrite: bool = False) -> Scenario:
    """Register the arena of a ROS map YAML (see :mod:`trajslam_bench.world.ros_map`) or of a
    room polygon JSON (see :mod:`trajslam_bench.world.polygon_map`), at ``scale``."""
    from trajslam_bench.world.polygon_map import POLYGON_SUFFIXES, polygon_scenario
    from trajslam_bench.world.ros_map import map_scenario

    make = polygon_scenario if Path(path).suffix.lower() in POLYGON_SUFFIXES else map_scenario
    scenario = make(path, scale=scale, name=name, version=version, description=description)
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"scenario {name!r} is already registered")
    _REGISTRY[name] = scenario
    return scenario


def get_scenario(name: str | Path | Scenario) -> Scenario:
    """A scenario by registry name, the scenario of an MJCF file path (``*.xml``, ``*.mjcf``), or of a
    ROS map YAML (``*.yaml``, ``*.yml``; see :mod:`trajslam_bench.world.ros_map`), or of a room
    polygon JSON (``*.json``, HouseExpo's format; see :mod:`trajslam_bench.world.polygon_map`), or
    the mixture of registered scenarios joined by ``+`` (``wall-1+maze``: each seed plays one
    member's episode of that seed; see :mod:`trajslam_bench.world.mixture`)."""
    if isinstance(name, Scenario):
        return name
    _load_builtins()
    key = str(name)
    if key in _REGISTRY:
        return _REGISTRY[key]
    if SEPARATOR in key and not Path(key).suffix:
        return _mixture_of(key)
    from trajslam_bench.world.user_arena import MJCF_SUFFIXES, mjcf_scenario

    from trajslam_bench.world.ros_map import MAP_SUFFIXES, map_scenario

    if Path(key).suffix.lower() in MJCF_SUFFIXES:
        return mjcf_scenario(key)
    if Path(key).suffix.lower() in MAP_SUFFIXES:
        return map_scenario(key)
    from trajslam_bench.world.polygon_map import POLYGON_SUFFIXES, polygon_scenario

    if Path(key).suffix.lower() in POLYGON_SUFFIXES:
        return polygon_scenario(key)
    raise ArenaError(f"unknown scenario {key!r}; known: {', '.join(scenario_names())} "
                     f"(or a path to an MJCF {' / '.join(MJCF_SUFFIXES)} file, a ROS map "
                     f"{' / '.join(MAP_SUFFIXES)} file or a room polygon {' / '.join(POLYGON_SUFFIXES)} file)")


def scenario_names() -> list[str]:
    """Names of all registered scenarios, built-in first."""
    _load_builtins()
    return list(_REGISTRY)


def is_registered(scenario: Scenario) -> bool:
    """Whether ``scenario`` is the one registered under its name (not an arena file's, or a copy),
    or the mixture of registered scenarios that name gives."""
    _load_builtins()
    return _REGISTRY.get(scenario.name) is scenario or _MIXTURES.get(scenario.name) is scenario


_MIXTURES: dict[str, MixedScenario] = {}


def _mixture_of(key: str) -> MixedScenario:
    """The mixture ``a+b+...`` of registered scenarios (one object per name, like the registry's)."""
    if key not in _MIXTURES:
        members = []
        for part in key.split(SEPARATOR):
            if part not in _REGISTRY:
                raise ArenaError(f"unknown scenario {part!r} in the mixture {key!r}; "
                                 f"known: {', '.join(scenario_names())}")
            members.append(_REGISTRY[part])
        _MIXTURES[key] = mixture(members)
    return _MIXTURES[key]


def make_arena(name: str | Path | Scenario, seed: int | None = 0) -> Arena:
    """Shortcut: the arena of scenario ``name`` for ``seed``."""
    return get_scenario(name).make(seed)


_loaded = False


def _load_builtins() -> None:
    global _loaded
    if not _loaded:
        _loaded = True
        for module in _BUILTIN_MODULES:
            importlib.import_module(f"{__name__}.{module}")
