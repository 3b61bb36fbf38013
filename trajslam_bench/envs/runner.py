"""The episode runner: any high-level agent with any low-level agent, through one loop.

Every score of the suite goes through :func:`run_episode` (and :func:`run_protocol`, which
loops it over seeds and episodes). Metrics come back as plain JSON types, per trajectory
and per episode, with the SPEC.md definitions (:mod:`trajslam_bench.metrics`).
"""

from __future__ import annotations

import time
from typing import Callable, Iterable

import numpy as np

from trajslam_bench.agents.base import Agent, make_agent
from trajslam_bench.envs.episode import Episode, EpisodeConfig, TickRecord
from trajslam_bench.envs.observations import high_level_observation, low_level_observation
from trajslam_bench.metrics import average_metrics, collision_free_trajectories

__all__ = ["run_episode", "run_protocol", "choose_target", "choose_trajectory_action", "episode_metrics",
           "agent_seed", "FIXED"]

FIXED = "fixed"
"""High-level agent name meaning: follow the scenario's prescribed sensing locations."""


def agent_seed(seed: int, episode: int, level: str) -> int:
    """A reproducible per-episode seed for an agent, independent of the world's streams."""
    return int(np.random.SeedSequence([int(seed), int(episode), 1 if level == "high" else 2]).generate_state(1)[0])


def choose_target(episode: Episode, high: Agent | None) -> dict:
    """Let ``high`` pick the next sensing location (or take the next prescribed one).

    ``high=None`` follows the scenario's fixed sensing locations.
    """
    if high is None:
        if not episode.has_fixed_locations:
            raise ValueError(f"scenario {episode.arena.name!r} has no fixed sensing locations; choose a high-level agent")
        episode.set_target_point(episode.next_fixed_location())
        return {}
    obs = high_level_observation(episode, episode.config.max_landmarks)
    action = high.act(obs, episode.context("high"))
    return episode.set_target(action)


def choose_trajectory_action(episode: Episode, low: Agent) -> np.ndarray:
    """Let ``low`` shape the trajectory to the current sensing location."""
    obs = low_level_observation(episode, episode.config.max_landmarks)
    return np.asarray(low.act(obs, episode.context("low")), float)


def episode_metrics(episode: Episode) -> dict:
    """Episode-level metrics: averages over trajectories (eq. 4.21) plus coverage and safety."""
    per = [t.as_dict() for t in episode.trajectories]
    avg = average_metrics([{k: t[k] for k in ("rmse_position", "rmse_orientation", "rmse_landmarks")} for t in per]) \
        if per else {"rmse_position": float("nan"), "rmse_orientation": float("nan"), "rmse_landmarks": float("nan")}
    quality = episode.map_quality()
    return {
        **avg,
        "coverage": float(episode.coverage),
        "trajectories": len(per),
        "collision_free": collision_free_trajectories([t["collided"] for t in per]),
        "collided": bool(episode.collided),
        "aborted": episode.aborted,
        "ticks": int(episode.tick),
        "landmarks": int(len(episode.arena.landmarks)),
        "landmarks_in_state": int(episode.ekf.n_landmarks),
        "map_accuracy": float(quality["accuracy"]),
        "explored_area_m2": float(quality["explored_area_m2"]),
        "explored_share": float(quality["explored_share"]),
        "sum_trace_P": float(sum(t["sum_trace_P"] for t in per)),
    }


def run_episode(config: EpisodeConfig | Episode, high: Agent | str | None, low: Agent | str, seed: int | None,
                episode_index: int = 0, on_tick: Callable[[TickRecord], None] | None = None,
                reset_seed: bool = True) -> dict:
    """Run one episode of the full hierarchy and return its metrics.

    Args:
        config: the episode settings, or an :class:`Episode` to reuse (its model is cached).
        high: high-level agent (name or instance); ``None`` or ``"fixed"`` follows the
            scenario's prescribed sensing locations.
        low: low-level agent (name or instance).
        seed: the protocol seed; with ``reset_seed`` the world is reset with it, otherwise
            the world draws the next episode of the sequence it started.
        episode_index: the episode's number under ``seed`` (for the agents' seeds).
        on_tick: observer of every tick (rendering, tracing).

    Returns:
        ``{"seed", "episode", "high", "low", <episode metrics>, "per_trajectory": [...],
        "wall_time_s", "timings_s"}``.
    """
    episode = config if isinstance(config, Episode) else Episode(config)
    if on_tick is not None:
        episode.on_tick = on_tick
    high_agent = None if high in (None, FIXED) else make_agent("high", high)
    low_agent = make_agent("low", low)
    t0 = time.perf_counter()
    episode.reset(seed if reset_seed else None)
    if high_agent is not None:
        high_agent.reset(agent_seed(seed or 0, episode_index, "high"))
    low_agent.reset(agent_seed(seed or 0, episode_index, "low"))
    episode.follow_fixed = high_agent is None
    timings_before = {**episode.timings, **episode.world.timings}
    while not episode.done:
        choose_target(episode, high_agent)
        if episode.aborted is not None:  # no valid sensing location
            break
        episode.run_trajectory(choose_trajectory_action(episode, low_agent))
    wall = time.perf_counter() - t0
    timings = {k: v - timings_before[k] for k, v in {**episode.timings, **episode.world.timings}.items()}
    return {
        "seed": seed, "episode": int(episode_index), "episode_seed": episode.world.episode_seed,
        "scenario": episode.arena.name, "high": FIXED if high_agent is None else high_agent.name,
        "low": low_agent.name, **episode_metrics(episode),
        "per_trajectory": [t.as_dict() for t in episode.trajectories],
        "wall_time_s": wall, "timings_s": timings,
    }


def run_protocol(config: EpisodeConfig | Episode, high: str | None, low: str, seeds: Iterable[int], episodes: int,
                 on_episode_start: Callable[[int, int], Callable[[TickRecord], None] | None] | None = None,
                 on_episode_end: Callable[[dict, Episode], None] | None = None) -> list[dict]:
    """``episodes`` episodes for each seed: episode 0 resets the world with the seed, the
    next ones follow the sequence that seed starts (thesis protocol: 20 per seed).

    Args:
        config: the settings, or an :class:`Episode` to drive (e.g. one recording traces).
        on_episode_start: ``(seed, k) -> on_tick observer or None`` before each episode.
        on_episode_end: ``(result, episode)`` after each episode (progress, saving traces).
    """
    episode = config if isinstance(config, Episode) else Episode(config)
    results = []
    for seed in seeds:
        for k in range(episodes):
            episode.on_tick = on_episode_start(seed, k) if on_episode_start is not None else None
            result = run_episode(episode, high, low, seed, k, reset_seed=(k == 0))
            results.append(result)
            if on_episode_end is not None:
                on_episode_end(result, episode)
    return results
