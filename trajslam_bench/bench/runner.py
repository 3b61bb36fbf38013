"""The protocol runner: any high-level agent with any low-level agent, one episode at a time.

Every score of the suite goes through :func:`run_episode`. An episode is identified by the
protocol seed and its index: the world starts the episode :func:`~trajslam_bench.seeding.episode_seed`
``(seed, k)`` defines and both agents are seeded with
:func:`~trajslam_bench.seeding.agent_seed` of it, exactly as the Gymnasium environments
seed their partner agent, so an episode scores the same through the runner, an
environment, a process pool or another machine. Metrics follow their definitions in
:mod:`trajslam_bench.metrics`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

from trajslam_bench.bench.records import EpisodeRecord, episode_metrics
from trajslam_bench.contract import Agent
from trajslam_bench.contract import PRESCRIBED
from trajslam_bench.envs.decisions import choose_target, choose_trajectory_action
from trajslam_bench.envs.episode import Episode, EpisodeConfig, TickRecord
from trajslam_bench.registry import make_agent
from trajslam_bench.seeding import agent_seed, episode_seed

__all__ = ["run_episode", "run_protocol", "FIXED"]

FIXED = PRESCRIBED
"""The high-level agent that follows the scenario's prescribed sensing locations (an older name)."""


def run_episode(config: EpisodeConfig | Episode, high: Agent | str, low: Agent | str, seed: int,
                episode_index: int = 0, on_tick: Callable[[TickRecord], None] | None = None,
                track: str | None = None) -> EpisodeRecord:
    """Run episode ``episode_index`` of protocol seed ``seed`` with the full hierarchy.

    Args:
        config: the episode settings, or an :class:`Episode` to reuse (its model is cached).
        high: high-level agent (name or instance); ``"fixed"`` follows the scenario's
            prescribed sensing locations.
        low: low-level agent (name or instance). Instances are reused (reset per episode).
        seed: the protocol seed (one of the test seeds, say).
        episode_index: ``k``, the episode's number under ``seed``.
        on_tick: observer of every tick (rendering, tracing).
        track: the track name to record (scoring runs).

    Returns:
        The :class:`~trajslam_bench.bench.records.EpisodeRecord`.
    """
    episode = config if isinstance(config, Episode) else Episode(config)
    if on_tick is not None:
        episode.on_tick = on_tick
    high_agent = make_agent("high", high)
    low_agent = make_agent("low", low)
    world_seed = episode_seed(seed, episode_index)
    t0 = time.perf_counter()
    episode.reset(world_seed)
    high_agent.reset(agent_seed(world_seed, "high"))
    low_agent.reset(agent_seed(world_seed, "low"))
    episode.follow_fixed = high_agent.prescribed
    timings_before = {**episode.timings, **episode.world.timings}
    while not episode.done:
        choose_target(episode, high_agent)
        if episode.done:  # no valid sensing location, or a collision backing off
            break
        episode.run_trajectory(choose_trajectory_action(episode, low_agent))
    wall = time.perf_counter() - t0
    timings = {k: v - timings_before[k] for k, v in {**episode.timings, **episode.world.timings}.items()}
    arena = episode.arena
    if arena is None:  # reset() above loaded one
        raise RuntimeError("the episode has no arena after reset()")
    return EpisodeRecord(
        track=track, scenario=arena.name, high=high_agent.name,
        low=low_agent.name, seed=int(seed), episode=int(episode_index), episode_seed=world_seed,
        **episode_metrics(episode), per_trajectory=[t.as_dict() for t in episode.trajectories],
        wall_time_s=wall, timings_s=timings)


def run_protocol(config: EpisodeConfig | Episode, high: Agent | str, low: Agent | str, seeds: Iterable[int],
                 episodes: int,
                 on_episode_start: Callable[[int, int], Callable[[TickRecord], None] | None] | None = None,
                 on_episode_end: Callable[[EpisodeRecord, Episode], None] | None = None,
                 track: str | None = None) -> list[EpisodeRecord]:
    """``episodes`` episodes for each seed (the thesis's protocol: 20 per seed), in one process.

    The agents are built once and reset for every episode.

    Args:
        config: the settings, or an :class:`Episode` to drive (e.g. one recording traces).
        on_episode_start: ``(seed, k) -> on_tick observer or None`` before each episode.
        on_episode_end: ``(record, episode)`` after each episode (progress, saving traces).
    """
    episode = config if isinstance(config, Episode) else Episode(config)
    high_agent = make_agent("high", high)
    low_agent = make_agent("low", low)
    records = []
    for seed in seeds:
        for k in range(episodes):
            episode.on_tick = on_episode_start(seed, k) if on_episode_start is not None else None
            record = run_episode(episode, high_agent, low_agent, seed, k, track=track)
            records.append(record)
            if on_episode_end is not None:
                on_episode_end(record, episode)
    return records
