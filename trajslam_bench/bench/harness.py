"""Scoring agents on tracks: episode tasks, failure isolation, and a process pool.

A scoring run is a list of :class:`EpisodeTask` (track, agent, seed, episode index), each a
pure function of its identity. :func:`evaluate` skips the ones a
:class:`~trajslam_bench.bench.store.ResultStore` already holds, runs the rest in batches
on a pool of supervised worker processes (both cores by default) and
appends each finished episode to the store as it arrives. In a worker
(:mod:`~trajslam_bench.bench.worker`, which both backends run), each track's
:class:`~trajslam_bench.envs.episode.Episode` and each agent are built once and reused for
every episode of the run. ``backend="ray"`` runs the same batches as Ray tasks instead
(:mod:`trajslam_bench.bench.ray_backend`: a local Ray instance, or a cluster), with the same
records, store and failure isolation.

One failing agent does not stop the run: an agent that raises anything (``SystemExit``
and every other ``BaseException`` included), returns NaN or an action of the wrong shape,
kills its process (``os._exit``, a crash of the interpreter) or takes longer than
``decision_timeout`` seconds over one call (:data:`DECISION_TIMEOUT_S` by default) gets a
``"failed"`` record for that episode whose ``error`` names the reason, and every other
episode still runs.

Containment (the local backend, any number of workers, ``workers=1`` included): every
episode runs in a worker process that the parent supervises, one episode at a time (a
worker runs one batch, one track and agent, after another). Inside the worker, an agent
under test that is not registered ``privileged`` runs in a process of its own
(:mod:`~trajslam_bench.bench.agent_process`: a fresh interpreter that never holds the
episode, so it cannot reach the ground truth; one per agent per worker, started afresh
after a failure); it enforces the decision time limit at the call and turns the death of
the agent's process into a retry, then a failed record. Privileged agents and the track's
partner agent run in the worker. A worker that dies is replaced and only its current
episode is retried (``retries`` times, then recorded as failed with the worker's exit code
or signal); a worker whose in-process agent is inside one call (``build``, ``reset`` or
``act``) for longer than the time limit is killed and its episode recorded as failed.
Workers and agent processes end with their parent, even when it is killed with SIGKILL
(Linux: ``PR_SET_PDEATHSIG``; elsewhere a watchdog thread that notices the parent is gone
within a second). :func:`~trajslam_bench.bench.worker.run_batch` (what a pool worker and
a Ray task both run) isolates agents the same way and turns exceptions into failed records,
but cannot outlive ``os._exit`` of an agent run in-process: the Ray backend relies on Ray's
own worker processes and task retries for that.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import time
from collections import deque
from multiprocessing.connection import wait as wait_ready
from collections.abc import Callable, Iterable, Sequence

from trajslam_bench.bench import ray_backend
from trajslam_bench.bench.agent_process import die_with_parent, enter_worker, exit_reason, one_thread
from trajslam_bench.bench.records import EpisodeRecord
from trajslam_bench.bench.store import ResultStore
from trajslam_bench.bench.tracks import Track
from trajslam_bench.bench.worker import (DECISION_TIMEOUT_S, AgentFailure, EpisodeTask, default_workers, failed_record,
                                         partner_specs, run_batch)
from trajslam_bench.registry import AgentSpec, agent_spec, agent_specs

__all__ = ["EpisodeTask", "AgentFailure", "plan", "contenders", "evaluate", "WorkerPool", "run_batch", "partner_specs",
           "default_workers", "BACKENDS", "DECISION_TIMEOUT_S"]

BACKENDS = ("local", "ray")
"""Where :func:`evaluate` runs episodes: a local process pool, or Ray tasks."""


def contenders(level: str | None = None) -> list[AgentSpec]:
    """Every registered agent (of one level) that can be scored: all but the partner-only ones."""
    return [s for s in agent_specs() if not s.partner_only and (level is None or s.level == level)]


def plan(tracks: Iterable[Track], agents: Iterable[AgentSpec | str], episodes: int | None = None,
         seeds: Sequence[int] | None = None) -> list[EpisodeTask]:
    """Every episode of every agent on every track of its level.

    Args:
        tracks: the tracks.
        agents: agent specs, or names (looked up at each track's level; a name missing at a
            level is skipped there, as is an agent that plays only as a partner).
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
            if spec.level != track.level or spec.partner_only:
                continue
            for seed in (seeds if seeds is not None else track.seeds):
                for k in range(episodes if episodes is not None else track.episodes):
                    out.append(EpisodeTask(track, spec, int(seed), k))
    return out


def _pool_context():
    # a process that has started Ray holds gRPC threads and handles that a forked copy can crash on,
    # so then the workers fork from a clean server process instead
    methods = mp.get_all_start_methods()
    if "ray" in sys.modules and "forkserver" in methods:
        return mp.get_context("forkserver")
    return mp.get_context("fork" if "fork" in methods else "spawn")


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
             ray_address: str | None = None, decision_timeout: float | None = DECISION_TIMEOUT_S,
             episode_timeout: float | None = None, isolation: bool = True,
             pool: WorkerPool | None = None) -> list[EpisodeRecord]:
    """Score every task not already in ``store``; the records of all tasks, in task order.

    Args:
        tasks: from :func:`plan`.
        store: where finished episodes go (and are read back from); ``None`` keeps them in memory.
        workers: supervised worker processes (default: the CPUs available; 1 is one worker
            process, never this one, so no agent can take the run down).
            Under Ray: the CPUs of the local Ray instance it starts (a cluster has its own).
        batch_size: episodes a worker runs per task it is sent.
        progress: a tqdm progress bar on stderr.
        retries: times an episode whose worker dies is run again (under Ray: a batch, by
            Ray's task retries, then split into single episodes) before it is recorded as failed.
        on_record: called with ``(key, record)`` as each episode finishes.
        backend: ``"local"`` (a process pool on this machine) or ``"ray"`` (Ray tasks; see
            :mod:`trajslam_bench.bench.ray_backend`). The records are the same.
        ray_address: the Ray cluster to use (default ``$RAY_ADDRESS``; without either, a
            local Ray instance is started and shut down after the run).
        decision_timeout: seconds one call into the agent under test (build, reset, act) may
            take before its episode is recorded as failed (default :data:`DECISION_TIMEOUT_S`;
            ``None``: no limit). Under Ray: the isolated agents' calls only.
        episode_timeout: seconds one whole episode may take (default ``None``: no limit).
            Local backend only.
        isolation: run each agent under test that is not privileged in a process of its
            own (the default; see :mod:`~trajslam_bench.bench.agent_process`). ``False``
            runs it in the worker beside the episode, where it could reach the ground
            truth: for measuring what isolation costs, never for leaderboard scores.
        pool: a :class:`WorkerPool` whose workers run the episodes and are kept for the
            next call (local backend; default: workers started for this call alone).

    Raises:
        ValueError: an unknown backend.
        ImportError: ``backend="ray"`` without Ray installed (the message says how to
            install it), before any episode runs.

    A ``KeyboardInterrupt`` stops the workers and propagates; every episode finished before
    it is in the store. A store that can be locked (:class:`~trajslam_bench.bench.store.ResultStore`)
    is locked before the first episode runs and released at the end.
    """
    from tqdm import tqdm

    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; one of {', '.join(BACKENDS)}")
    if backend == "ray":
        ray_backend.import_ray()  # the install hint before anything runs
    results: ResultStore | _MemoryStore = store if store is not None else _MemoryStore()
    acquire = getattr(results, "acquire", None)
    if acquire is not None:
        acquire()  # a second run on the same store refuses here, before it scores anything
    todo = [t for t in tasks if t.key not in results]
    ray_cpus = None if workers is None else max(1, int(workers))
    workers = default_workers() if workers is None else max(1, int(workers))
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit="ep", desc="scoring", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)

    def finished(pairs):
        for key, record in pairs:
            results.add(key, record)
            if on_record is not None:
                on_record(key, record)
        bar.update(len(pairs))

    partners = partner_specs(todo)  # from this registry, whatever the workers' holds
    try:
        if todo and backend == "ray":
            ray_backend.run_batches(_batches(todo, batch_size), finished, partners, address=ray_address,
                                    num_cpus=ray_cpus, retries=retries, isolation=isolation,
                                    decision_timeout=decision_timeout)
        elif todo:
            _supervise(_batches(todo, batch_size), workers, finished, partners, decision_timeout, episode_timeout,
                       retries, isolation, keep=pool)
    finally:
        bar.close()
        release = getattr(results, "release", None)
        if release is not None:
            release()
    return results.records([t.key for t in tasks])


def _worker_main(conn, clock, partners, settings) -> None:
    """A supervised worker: run the episodes the parent sends, one at a time, until told to stop."""
    enter_worker(clock, settings["decision_timeout"])
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends its workers
    one_thread()  # measured: pool episodes of a TD3 agent ran at half speed without
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            os._exit(1)
        if message is None:
            return
        task, changed = message
        if changed is not None:  # a kept worker's next run: its partners' specs
            partners = changed
        conn.send(run_batch([task], partners, **settings)[0])


class _Worker:
    """One supervised worker process, its pipe, and the clock of its agent's current call."""

    def __init__(self, ctx, partners, settings) -> None:
        self.conn, child = ctx.Pipe()
        self.clock = ctx.RawValue("d", 0.0)
        self.settings, self.partners = settings, partners
        self.proc = ctx.Process(target=_worker_main, args=(child, self.clock, partners, settings), daemon=True,
                                name="trajslam-bench worker")
        self.proc.start()
        child.close()
        self.task: EpisodeTask | None = None
        self.batch: deque[EpisodeTask] = deque()  # the rest of the batch this worker is running
        self.started = 0.0

    def send(self, task: EpisodeTask, partners) -> None:
        """Start ``task``; ``partners`` go with it only when they are not the ones the worker holds."""
        self.task, self.started = task, time.monotonic()
        self.clock.value = 0.0
        changed = None if partners is self.partners else partners
        self.partners = partners
        self.conn.send((task, changed))

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)
        self.conn.close()

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.proc.join(5)
        self.kill()


class WorkerPool:
    """Supervised worker processes kept alive between :func:`evaluate` calls.

    Each :func:`evaluate` call otherwise starts its workers afresh, and every worker builds
    its tracks' episodes and starts its agents' processes again. A caller that scores many
    small runs one after another (``pytest --benchmark``: one per track and agent) passes
    one pool to all of them, so what a worker built for one run serves the next. Workers
    that failed, or whose settings (isolation, time limit, retries) differ from a call's,
    are replaced; records do not depend on which worker ran an episode.

    Use it as a context manager (or call :meth:`close`): the workers end with it.
    """

    def __init__(self) -> None:
        self._idle: list[_Worker] = []

    def take(self, ctx, partners, settings: dict, n: int) -> list[_Worker]:
        """``n`` workers with ``settings``: kept ones first, new ones for the rest.

        Kept workers with other settings, or dead, are ended; spare ones stay in the pool.
        """
        fit = [w for w in self._idle if w.settings == settings and w.proc.is_alive()]
        for w in self._idle:
            if w not in fit:
                w.stop()
        taken, self._idle = fit[:n], fit[n:]
        return taken + [_Worker(ctx, partners, settings) for _ in range(n - len(taken))]

    @property
    def pids(self) -> list[int]:
        """The process ids of the idle workers it holds."""
        return [w.proc.pid for w in self._idle if w.proc.pid is not None]

    def keep(self, workers: list[_Worker]) -> None:
        """Hold ``workers`` (idle, alive) for the next call."""
        self._idle += workers

    def close(self) -> None:
        """End every worker the pool holds."""
        for w in self._idle:
            w.stop()
        self._idle = []

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _supervise(batches: Sequence[Sequence[EpisodeTask]], workers: int, finished, partners,
               decision_timeout: float | None, episode_timeout: float | None, retries: int,
               isolation: bool = True, keep: WorkerPool | None = None) -> None:
    """Run ``batches`` on ``workers`` supervised processes (see the module docstring).

    A worker takes a whole batch (one track and agent: it reuses what it built) and is sent
    its episodes one at a time, so the parent always knows which episode a dead or stuck
    worker was running. An idle worker with no batch left takes episodes from the longest
    batch another worker still has. With ``keep``, the workers come from that pool and go
    back to it after a clean run.
    """
    from collections import Counter

    ctx = _pool_context()
    queue = deque(deque(b) for b in batches if b)
    deaths: Counter = Counter()
    settings = {"isolation": isolation, "decision_timeout": decision_timeout, "retries": retries}
    n = min(workers, len(queue))
    pool: list[_Worker] = (keep.take(ctx, partners, settings, n) if keep is not None
                           else [_Worker(ctx, partners, settings) for _ in range(n)])
    clean = False
    try:
        while queue or any(w.task is not None or w.batch for w in pool):
            for w in pool:
                if w.task is not None:
                    continue
                if not w.batch and queue:
                    w.batch = queue.popleft()
                if not w.batch:
                    donor = max((o for o in pool if len(o.batch) > 1), key=lambda o: len(o.batch), default=None)
                    if donor is not None:
                        w.batch.append(donor.batch.pop())
                if w.batch:
                    w.send(w.batch.popleft(), partners)
            busy = [w for w in pool if w.task is not None]
            wait_ready([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=0.25)
            now = time.monotonic()
            for w in busy:
                task, failure = w.task, None
                if task is None:  # every busy worker holds one
                    continue
                try:
                    if w.conn.poll():
                        pair = w.conn.recv()
                        w.task = None
                        finished([pair])
                        continue
                except (EOFError, OSError):
                    pass
                agent = f"{task.agent.level}-level agent {task.agent.name!r}"
                if not w.proc.is_alive() or w.conn.closed:
                    w.proc.join(5)
                    deaths[task.key] += 1
                    reason = exit_reason(w.proc.exitcode)
                    if deaths[task.key] <= retries:
                        w.batch.appendleft(task)
                    else:
                        failure = (f"{agent}: the worker process running it died {deaths[task.key]} times "
                                   f"(last: {reason}; os._exit, a crash of the interpreter, or a kill)")
                elif w.clock.value and now > w.clock.value:  # the deadline of the agent's current call
                    failure = (f"{agent}: one call into it (build, reset or act) ran over the decision time limit "
                               f"of {decision_timeout:g} s; its worker was killed")
                elif episode_timeout is not None and now - w.started > episode_timeout:
                    failure = (f"{agent}: the episode ran over its time limit of {episode_timeout:g} s; its worker "
                               f"was killed")
                else:
                    continue
                w.kill()
                rest = w.batch
                pool.remove(w)
                if failure is not None:
                    finished([(task.key, failed_record(task, failure))])
                if rest or queue:
                    fresh = _Worker(ctx, partners, settings)
                    fresh.batch = rest
                    pool.append(fresh)
        clean = True
    finally:
        if clean and keep is not None:
            keep.keep(pool)
        else:
            for w in pool:
                (w.stop if clean else w.kill)()


class _MemoryStore(dict):
    def add(self, key, record):
        self[key] = record

    def records(self, keys):
        return [self[k] for k in keys if k in self]
