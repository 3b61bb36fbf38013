"""Scoring agents on tracks: episode tasks, failure isolation, and a process pool.

A scoring run is a list of :class:`EpisodeTask` (track, agent, seed, episode index), each a
pure function of its identity. :func:`evaluate` skips the ones a
:class:`~trajslam_bench.bench.store.ResultStore` already holds, runs the rest in batches
on a pool of worker processes (both cores by default; ``workers=1`` runs in-process) and
appends each finished episode to the store as it arrives. In a worker, each track's
:class:`~trajslam_bench.envs.episode.Episode` and each agent are built once and reused for
every episode of the run. ``backend="ray"`` runs the same batches as Ray tasks instead
(:mod:`trajslam_bench.bench.ray_backend`: a local Ray instance, or a cluster), with the same
records, store and failure isolation.

One failing agent does not stop the run: an agent that raises, or returns NaN or an
action of the wrong shape, gets a ``"failed"`` record for that episode with the error,
and every other episode still runs. A worker process that dies costs only its unfinished
batch, which is retried in a fresh pool.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from collections.abc import Callable, Iterable, Mapping, Sequence

import numpy as np

from trajslam_bench.bench.records import EpisodeRecord
from trajslam_bench.bench.runner import FIXED, run_episode
from trajslam_bench.bench.store import ResultStore, episode_key
from trajslam_bench.bench.tracks import Track
from trajslam_bench.contract import ACTION_DIMS, Agent
from trajslam_bench.envs.episode import Episode
from trajslam_bench.registry import AgentSpec, agent_spec
from trajslam_bench.seeding import episode_seed

__all__ = ["EpisodeTask", "AgentFailure", "plan", "evaluate", "run_batch", "partner_specs", "default_workers",
           "BACKENDS"]

BACKENDS = ("local", "ray")
"""Where :func:`evaluate` runs episodes: a local process pool, or Ray tasks."""


class AgentFailure(RuntimeError):
    """The agent under test misbehaved (raised, or returned NaN or a wrongly shaped action)."""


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
                           self.agent.version, self.seed, self.episode)


def plan(tracks: Iterable[Track], agents: Iterable[AgentSpec | str], episodes: int | None = None,
         seeds: Sequence[int] | None = None) -> list[EpisodeTask]:
    """Every episode of every agent on every track of its level.

    Args:
        tracks: the tracks.
        agents: agent specs, or names (looked up at each track's level; a name missing at a
            level is skipped there).
        episodes: episodes per seed (default: each track's own, 20).
        seeds: protocol seeds (default: each track's own, the five test seeds).
    """
    out = []
    agents = list(agents)
    for track in tracks:
        for a in agents:
            if isinstance(a, str):
                try:
                    spec = agent_spec(track.level, a)
                except KeyError:
                    continue
            else:
                spec = a
            if spec.level != track.level:
                continue
            for seed in (seeds if seeds is not None else track.seeds):
                for k in range(episodes if episodes is not None else track.episodes):
                    out.append(EpisodeTask(track, spec, int(seed), k))
    return out


class _Guarded(Agent):
    """The agent under test, with its actions checked before the loop uses them."""

    def __init__(self, inner: Agent) -> None:
        self.inner, self.level, self.name = inner, inner.level, inner.name

    def reset(self, seed: int | None = None) -> None:
        try:
            self.inner.reset(seed)
        except Exception as exc:
            raise AgentFailure(f"reset() raised {type(exc).__name__}: {exc}") from exc

    def act(self, observation, context=None) -> np.ndarray:
        try:
            action = self.inner.act(observation, context)
        except Exception as exc:
            raise AgentFailure(f"act() raised {type(exc).__name__}: {exc}") from exc
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError) as exc:
            raise AgentFailure(f"act() returned {type(action).__name__}, not a numeric array") from exc
        n = ACTION_DIMS[self.level]
        if a.shape != (n,):
            raise AgentFailure(f"act() returned an action of shape {a.shape}; a {self.level}-level action is ({n},)")
        if not np.all(np.isfinite(a)):
            raise AgentFailure(f"act() returned a non-finite action {a.tolist()}")
        return a


# per worker process: built once per run
_EPISODES: dict[tuple, Episode] = {}
_AGENTS: dict[tuple, Agent] = {}


def _spec_key(spec: AgentSpec) -> tuple:
    # two specs under one name (a test's variants, a re-registered agent) must not share a build
    f = spec.factory
    factory = f if isinstance(f, str) else f"{getattr(f, '__module__', '?')}:{getattr(f, '__qualname__', repr(f))}"
    return (spec.level, spec.name, spec.version, spec.source, factory, repr(sorted(spec.kwargs.items())))


def _agent(spec: AgentSpec) -> Agent:
    key = _spec_key(spec)
    if key not in _AGENTS:
        _AGENTS[key] = spec.build()
    return _AGENTS[key]


def _failed(task: EpisodeTask, error: str) -> EpisodeRecord:
    high, low = task.track.pair(task.agent.name)
    return EpisodeRecord(track=task.track.name, scenario=task.track.scenario, high=high, low=low, seed=task.seed,
                         episode=task.episode, episode_seed=episode_seed(task.seed, task.episode), status="failed",
                         error=error)


def run_batch(tasks: Sequence[EpisodeTask],
              partners: Mapping[tuple[str, str], AgentSpec] | None = None) -> list[tuple[str, EpisodeRecord]]:
    """Run tasks in this process (what a worker does): ``(key, record)`` per task, in order.

    Args:
        tasks: the episodes.
        partners: the specs of the tracks' partner agents by ``(level, name)``; a partner
            not given is looked up in this process's registry. ``"fixed"`` as a high-level
            partner follows the scenario's prescribed sensing locations.
    """
    out = []
    for task in tasks:
        track = task.track
        ekey = (track.name, track.version, str(track.scenario), repr(sorted(track.config.items())))
        try:
            if ekey not in _EPISODES:
                _EPISODES[ekey] = Episode(track.episode_config())
            try:
                agent = _Guarded(_agent(task.agent))
            except Exception as exc:
                raise AgentFailure(f"could not be built: {type(exc).__name__}: {exc}") from exc
            pkey = (track.partner_level, track.partner)
            if pkey == ("high", FIXED):
                partner = None
            else:
                partner = _agent(partners[pkey] if partners and pkey in partners else agent_spec(*pkey))
            high, low = (agent, partner) if track.level == "high" else (partner, agent)
            record = run_episode(_EPISODES[ekey], high, low, task.seed, task.episode, track=track.name)
        except AgentFailure as exc:
            record = _failed(task, f"{task.agent.level}-level agent {task.agent.name!r}: {exc}")
        except Exception as exc:  # the harness keeps going whatever an episode does
            record = _failed(task, f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}")
        out.append((task.key, record))
    return out


def partner_specs(tasks: Iterable[EpisodeTask]) -> dict[tuple[str, str], AgentSpec]:
    """The specs of the tasks' partner agents, looked up here by ``(level, name)`` (for :func:`run_batch`).

    A partner this registry does not know is left out: its episodes fail with the lookup's
    error where they run.
    """
    out = {}
    for key in {(t.track.partner_level, t.track.partner) for t in tasks}:
        if key == ("high", FIXED):
            continue
        try:
            out[key] = agent_spec(*key)
        except KeyError:
            pass
    return out


def _pool_context():
    # a process that has started Ray holds gRPC threads and handles that a forked copy can crash on,
    # so then the workers fork from a clean server process instead
    methods = mp.get_all_start_methods()
    if "ray" in sys.modules and "forkserver" in methods:
        return mp.get_context("forkserver")
    return mp.get_context("fork" if "fork" in methods else "spawn")


def _one_thread_per_worker() -> None:
    # the workers already share the CPUs out: a learned agent's torch (or BLAS) spreading
    # each one over every core as well oversubscribes them (measured: pool episodes of a
    # TD3 agent ran at half speed)
    os.environ["OMP_NUM_THREADS"] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def default_workers() -> int:
    """Both cores of this kind of machine: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def _batches(tasks: Sequence[EpisodeTask], size: int) -> list[list[EpisodeTask]]:
    groups: dict[tuple, list[EpisodeTask]] = {}
    for t in tasks:
        groups.setdefault((t.track.name, t.agent.level, t.agent.name), []).append(t)
    out = []
    for group in groups.values():
        out += [group[i:i + size] for i in range(0, len(group), size)]
    # long batches first keeps both workers busy to the end
    return out


def evaluate(tasks: Sequence[EpisodeTask], store: ResultStore | None = None, workers: int | None = None,
             batch_size: int = 5, progress: bool = True, retries: int = 2,
             on_record: Callable[[str, EpisodeRecord], None] | None = None, backend: str = "local",
             ray_address: str | None = None) -> list[EpisodeRecord]:
    """Score every task not already in ``store``; the records of all tasks, in task order.

    Args:
        tasks: from :func:`plan`.
        store: where finished episodes go (and are read back from); ``None`` keeps them in memory.
        workers: worker processes (default: the CPUs available; 1 runs in this process).
            Under Ray: the CPUs of the local Ray instance it starts (a cluster has its own).
        batch_size: episodes a worker runs per task it is sent.
        progress: a tqdm progress bar on stderr.
        retries: times a batch whose worker dies is run again (on its own; under Ray, by
            Ray's task retries, then split into single episodes) before its episodes are
            recorded as failed.
        on_record: called with ``(key, record)`` as each episode finishes.
        backend: ``"local"`` (a process pool on this machine) or ``"ray"`` (Ray tasks; see
            :mod:`trajslam_bench.bench.ray_backend`). The records are the same.
        ray_address: the Ray cluster to use (default ``$RAY_ADDRESS``; without either, a
            local Ray instance is started and shut down after the run).

    Raises:
        ValueError: an unknown backend.
        ImportError: ``backend="ray"`` without Ray installed (the message says how to
            install it), before any episode runs.

    A ``KeyboardInterrupt`` stops the workers and propagates; every episode finished before
    it is in the store.
    """
    from tqdm import tqdm

    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; one of {', '.join(BACKENDS)}")
    if backend == "ray":
        from trajslam_bench.bench import ray_backend

        ray_backend.import_ray()  # the install hint before anything runs
    store = store if store is not None else _MemoryStore()
    todo = [t for t in tasks if t.key not in store]
    ray_cpus = None if workers is None else max(1, int(workers))
    workers = default_workers() if workers is None else max(1, int(workers))
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit="ep", desc="scoring", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)

    def finished(pairs):
        for key, record in pairs:
            store.add(key, record)
            if on_record is not None:
                on_record(key, record)
        bar.update(len(pairs))

    partners = partner_specs(todo)  # from this registry, whatever the workers' holds
    try:
        if todo and backend == "ray":
            ray_backend.run_batches(_batches(todo, batch_size), finished, partners, address=ray_address,
                                    num_cpus=ray_cpus, retries=retries)
        elif todo and workers == 1:
            for batch in _batches(todo, batch_size):
                finished(run_batch(batch, partners))
        elif todo:
            # a dying worker breaks the whole pool: its unfinished batches run again in a fresh
            # one; after a second break each runs in a pool of its own, so the culprit is found
            # and marked failed after ``retries`` deaths while the others finish
            pending = _run_pool(_batches(todo, batch_size), workers, finished, partners)
            if pending:
                pending = _run_pool(pending, workers, finished, partners)
            for batch in pending:
                for _attempt in range(retries + 1):
                    if not _run_pool([batch], 1, finished, partners):
                        break
                else:
                    finished([(t.key, _failed(t, f"the worker process running it died {retries + 1} times"))
                              for t in batch])
    finally:
        bar.close()
    return store.records([t.key for t in tasks])


def _run_pool(batches, workers, finished, partners):
    """Run batches on a fresh pool; the batches lost to a broken pool (to run again)."""
    lost = []
    with ProcessPoolExecutor(max_workers=min(workers, len(batches)), mp_context=_pool_context(),
                             initializer=_one_thread_per_worker) as pool:
        futures = {pool.submit(run_batch, b, partners): b for b in batches}
        try:
            while futures:
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for f in done:
                    batch = futures.pop(f)
                    try:
                        finished(f.result())
                    except BrokenProcessPool:
                        lost.append(batch)
        except KeyboardInterrupt:
            # shutdown() forgets the processes (Python 3.9+ sets them to None): take them first
            processes = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for p in processes:
                p.terminate()
            raise
    return lost


class _MemoryStore(dict):
    def add(self, key, record):
        self[key] = record

    def records(self, keys):
        return [self[k] for k in keys if k in self]
