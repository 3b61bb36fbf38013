"""``load(level, scenario, task_kwargs, environment_kwargs)``, dm_control's ``suite.load`` convention."""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np

from trajslam_bench.dm.environment import Environment
from trajslam_bench.envs.episode import EpisodeConfig
from trajslam_bench.envs.high_level import HighLevelEnv
from trajslam_bench.envs.low_level import LowLevelEnv
from trajslam_bench.world.scenarios import get_scenario, scenario_names

__all__ = ["LEVELS", "ALL_TASKS", "load", "seed_from_random"]

_GYM_ENVS: dict[str, type[LowLevelEnv] | type[HighLevelEnv]] = {"low": LowLevelEnv, "high": HighLevelEnv}
LEVELS = tuple(_GYM_ENVS)
"""The domains: ``"low"`` (trajectory policy) and ``"high"`` (sensing-location policy)."""

ALL_TASKS = tuple((level, name) for level in LEVELS for name in scenario_names())
"""Every ``(level, scenario)`` pair registered when the module was imported, like
``dm_control.suite.ALL_TASKS``. :func:`load` also takes scenarios registered later and
paths to MJCF arena files."""

_ENVIRONMENT_KWARGS = ("flat_observation",)


def seed_from_random(random: int | np.random.RandomState | None) -> int | None:
    """The first episode's seed from dm_control's ``random`` task argument.

    An int is the seed itself (the Gymnasium environment's ``reset(seed=random)``); a
    ``numpy.random.RandomState`` gives its next ``randint(2**31 - 1)``; ``None`` leaves the
    choice to the environment.
    """
    if random is None:
        return None
    if isinstance(random, np.random.RandomState):
        return int(random.randint(2**31 - 1))
    if isinstance(random, (bool, np.bool_)) or not isinstance(random, (int, np.integer)):
        raise TypeError(f"random must be an int seed, a numpy.random.RandomState or None, got {random!r}")
    return int(random)


def _task_keywords(level: str) -> set[str]:
    params = inspect.signature(_GYM_ENVS[level].__init__).parameters
    named = {n for n, p in params.items() if p.kind is p.POSITIONAL_OR_KEYWORD and n not in ("self", "scenario")}
    return (named - {"render_mode"}) | (set(EpisodeConfig.__dataclass_fields__) - {"scenario"})


def load(level: str, scenario: str, task_kwargs: dict[str, Any] | None = None,
         environment_kwargs: dict[str, Any] | None = None) -> Environment:
    """The ``dm_env`` environment of ``scenario`` at ``level``.

    Mirrors ``dm_control.suite.load(domain_name, task_name, task_kwargs, environment_kwargs)``
    with the level as the domain and the scenario as the task::

        env = trajslam_bench.dm.load("low", "landmarks-30", task_kwargs={"random": 12})

    Args:
        level: ``"low"`` or ``"high"``.
        scenario: a scenario name (see :data:`ALL_TASKS`) or a path to an MJCF arena file.
        task_kwargs: ``random`` (an int seed, a ``numpy.random.RandomState`` or ``None``;
            see :func:`seed_from_random`), plus any keyword of the level's Gymnasium
            environment: ``reward``, ``high`` (low level), ``low`` (high level) and the
            :class:`~trajslam_bench.envs.EpisodeConfig` fields (``noise``,
            ``n_trajectories``, ...).
        environment_kwargs: interface options: ``flat_observation`` (bool, default False).

    Raises:
        ValueError: an unknown level, scenario or environment option.
        TypeError: an unknown task keyword, or a ``random`` of the wrong type.
    """
    if level not in _GYM_ENVS:
        raise ValueError(f"level {level!r} does not exist; levels: {', '.join(LEVELS)}")
    get_scenario(scenario)  # an unknown scenario fails here, naming the known ones
    task_kwargs = dict(task_kwargs or {})
    seed = seed_from_random(task_kwargs.pop("random", None))
    unknown = set(task_kwargs) - _task_keywords(level)
    if unknown:
        raise TypeError(f"unknown task keyword(s) for level {level!r}: {', '.join(sorted(unknown))}; "
                        f"known: random, {', '.join(sorted(_task_keywords(level)))}")
    environment_kwargs = dict(environment_kwargs or {})
    bad = set(environment_kwargs) - set(_ENVIRONMENT_KWARGS)
    if bad:
        raise ValueError(f"unknown environment option(s): {', '.join(sorted(bad))}; known: "
                         f"{', '.join(_ENVIRONMENT_KWARGS)}")
    gym_env = _GYM_ENVS[level](scenario=scenario, **task_kwargs)
    return Environment(gym_env, seed=seed, **environment_kwargs)
