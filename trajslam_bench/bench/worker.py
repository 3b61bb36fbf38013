"""What runs scored episodes in a worker process, whichever backend sent them.

Both backends of the harness (the local pool of :mod:`~trajslam_bench.bench.harness` and the
Ray tasks of :mod:`~trajslam_bench.bench.ray_backend`) hand their episodes to
:func:`run_batch` here, so ``trajslam-bench run`` on Ray, ``leaderboard``, ``verify`` and the
pytest plugin score every episode the same way. This module depends on neither backend.

A worker process builds each track's :class:`~trajslam_bench.envs.episode.Episode` and each
agent once (:data:`_EPISODES`, :data:`_AGENTS`) and reuses them for every episode it runs.
An agent under test that is not registered ``privileged`` runs in a process of its own
(:mod:`~trajslam_bench.bench.agent_process`); anything an episode raises becomes a
``"failed"`` record (:func:`failed_record`), and only the death of an isolated agent's
process is retried.
"""

from __future__ import annotations

import os
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trajslam_bench import DECISION_TIMEOUT_S
from trajslam_bench.bench.agent_process import (AgentDied, AgentFailure, Guarded, IsolatedAgent, Timed, contained,
                                                failure_from, isolable)
from trajslam_bench.bench.records import EpisodeRecord
from trajslam_bench.bench.runner import run_episode
from trajslam_bench.bench.store import episode_key
from trajslam_bench.bench.tracks import Track
from trajslam_bench.contract import Agent
from trajslam_bench.envs.episode import Episode
from trajslam_bench.registry import AgentSpec, agent_spec
from trajslam_bench.seeding import episode_seed

__all__ = ["EpisodeTask", "AgentFailure", "DECISION_TIMEOUT_S", "run_batch", "episode_picture", "partner_specs",
           "failed_record", "spec_key", "default_workers"]


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to score: ``agent`` on ``track``, episode ``episode`` of protocol seed ``seed``."""

    track: Track
    agent: AgentSpec
    seed: int
    episode: int

    @property
    def key(self) -> str:
        return episode_key(self.track.name, self.track.version, self.agent.level, self.agent.name,
                           self.agent.version, self.seed, self.episode, self.agent.source)


def default_workers() -> int:
    """Both cores of this kind of machine: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def spec_key(spec: AgentSpec) -> tuple:
    """What tells two agent specs apart, for caching what is built or shipped from one.

    Two specs under one name (a test's variants, a re-registered agent) must not share a
    build, so the factory and its arguments count too.
    """
    f = spec.factory
    factory = f if isinstance(f, str) else f"{getattr(f, '__module__', '?')}:{getattr(f, '__qualname__', repr(f))}"
    return (spec.level, spec.name, spec.version, spec.source, factory, repr(sorted(spec.kwargs.items())))


def failed_record(task: EpisodeTask, error: str) -> EpisodeRecord:
    """The ``"failed"`` record of ``task``, ``error`` saying why."""
    high, low = task.track.pair(task.agent.name)
    return EpisodeRecord(track=task.track.name, scenario=task.track.scenario_name, high=high, low=low, seed=task.seed,
                         episode=task.episode, episode_seed=episode_seed(task.seed, task.episode), status="failed",
                         error=error)


# per worker process: built once per run
_EPISODES: dict[tuple, Episode] = {}
_AGENTS: dict[tuple, Agent] = {}


def _agent(spec: AgentSpec, isolated: bool = False, timeout: float | None = None) -> Agent:
    key = (spec_key(spec), isolated)
    if key not in _AGENTS:
        _AGENTS[key] = IsolatedAgent(spec, timeout) if isolated else spec.build()
    return _AGENTS[key]


def run_batch(tasks: Sequence[EpisodeTask], partners: Mapping[tuple[str, str], AgentSpec] | None = None, *,
              isolation: bool = True, decision_timeout: float | None = DECISION_TIMEOUT_S,
              retries: int = 2) -> list[tuple[str, EpisodeRecord]]:
    """Run tasks in this process (what a worker does): ``(key, record)`` per task, in order.

    Args:
        tasks: the episodes.
        partners: the specs of the tracks' partner agents by ``(level, name)``; a partner
            not given is looked up in this process's registry.
        isolation: run an agent under test that is not privileged in a process of its own
            (:mod:`~trajslam_bench.bench.agent_process`, :func:`~trajslam_bench.bench.agent_process.isolable`).
            ``False`` runs it here, where it
            could reach the episode's ground truth: for measurements, never for scores
            anyone else relies on.
        decision_timeout: seconds one call into an isolated agent may take (``None``: no
            limit); an agent run here is timed by the supervising parent, if any.
        retries: times an episode whose isolated agent's process dies is run again before
            it is recorded as failed.
    """
    out = []
    for task in tasks:
        deaths = 0
        while True:
            try:
                record = _run_task(task, partners, isolation and isolable(task.agent), decision_timeout)
            except AgentDied as exc:
                deaths += 1
                if deaths <= retries:
                    continue
                record = failed_record(task, f"{task.agent.level}-level agent {task.agent.name!r}: the process "
                                             f"running it died {deaths} times (last: {exc}; os._exit, a crash of the "
                                             f"interpreter, or a kill)")
            break
        out.append((task.key, record))
    return out


def episode_picture(task: EpisodeTask, path: str | Path, partners: Mapping[tuple[str, str], AgentSpec] | None = None,
                    *, isolation: bool = True, decision_timeout: float | None = DECISION_TIMEOUT_S) -> EpisodeRecord:
    """Save the last frame of ``task``'s episode to ``path`` (PNG), its agent run as :func:`run_batch` runs it.

    The agent under test gets what it gets in a scored episode, its own process unless it
    is privileged, so a picture gives it no way to the ground truth that a score does not.

    Returns:
        The episode's record.

    Raises:
        AgentFailure: the episode failed (the record's error); nothing is written.
    """
    from trajslam_bench.render.episode_video import EpisodeVideo

    videos: list[EpisodeVideo] = []

    def watch(episode: Episode) -> Callable[[Any], None]:
        videos.append(EpisodeVideo(episode, last_only=True))
        return videos[-1].on_tick

    try:
        record = _run_task(task, partners, isolation and isolable(task.agent), decision_timeout, watch)
    except AgentDied as exc:
        raise AgentFailure(f"the process running it died ({exc})") from None
    if record.status == "failed" or not videos:
        raise AgentFailure(record.error or "the episode did not run")
    videos[-1].save(path)
    return record


def _run_task(task: EpisodeTask, partners: Mapping[tuple[str, str], AgentSpec] | None, isolated: bool,
              decision_timeout: float | None,
              watch: Callable[[Episode], Callable[[Any], None]] | None = None) -> EpisodeRecord:
    """One episode's record; raises :class:`AgentDied` only (to be retried).

    ``watch`` gives the episode's tick observer (a picture's), which is removed afterwards:
    the episode is cached for the next task.
    """
    track = task.track
    ekey = (track.name, track.version, str(track.scenario), repr(sorted(track.config.items())))
    try:
        if ekey not in _EPISODES:
            _EPISODES[ekey] = Episode(track.episode_config())
        try:
            if task.agent.partner_only:  # its decisions are not its own: the loop would not follow a wrapped one
                raise AgentFailure("plays only as a partner, not as the agent under test")
            if isolated:  # it times its own start and build
                agent = Guarded(_agent(task.agent, True, decision_timeout), False)
            else:
                with Timed():
                    agent = Guarded(_agent(task.agent), task.agent.privileged)
        except AgentFailure:
            raise
        except BaseException as exc:
            raise failure_from(exc, "could not be built:") from exc
        pkey = (track.partner_level, track.partner)
        partner = _agent(partners[pkey] if partners and pkey in partners else agent_spec(*pkey))
        high, low = (partner, agent) if track.level == "low" else (agent, partner)
        episode = _EPISODES[ekey]
        return run_episode(episode, high, low, task.seed, task.episode, track=track.name,
                           on_tick=None if watch is None else watch(episode))
    except AgentDied:
        raise
    except AgentFailure as exc:
        return failed_record(task, f"{task.agent.level}-level agent {task.agent.name!r}: {exc}")
    except BaseException as exc:  # the harness keeps going whatever an episode does
        if not contained(exc):
            raise
        return failed_record(task, f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}")
    finally:
        if ekey in _EPISODES:
            _EPISODES[ekey].on_tick = None


def partner_specs(tasks: Iterable[EpisodeTask]) -> dict[tuple[str, str], AgentSpec]:
    """The specs of the tasks' partner agents, looked up here by ``(level, name)`` (for :func:`run_batch`).

    A partner this registry does not know is left out: its episodes fail with the lookup's
    error where they run.
    """
    out: dict[tuple[str, str], AgentSpec] = {}
    for key in {(t.track.partner_level, t.track.partner) for t in tasks}:
        try:
            out[key] = agent_spec(*key)
        except KeyError:
            pass
    return out
