"""The Ray backend of the harness: the same batches of episodes as Ray tasks, on one machine or a cluster.

:func:`~trajslam_bench.bench.harness.evaluate` with ``backend="ray"`` sends each batch of
episodes here. A batch is one Ray task built from its episode identity (the track, the
agent's spec, the partner's spec and the ``(seed, k)`` of each episode), and a worker runs
it with the local backend's own :func:`~trajslam_bench.bench.worker.run_batch`, so the
records are the same, number for number, as on a laptop. Ray reuses its worker processes,
so each worker builds each track's episode and each agent once, as a pool worker does.

* **Where**: ``address`` (``--ray-address``), else the standard ``RAY_ADDRESS`` variable,
  names a running cluster (``ray start --head`` on one machine, ``ray start
  --address=HEAD:6379`` on the others). Without either, a local Ray instance with
  ``num_cpus`` CPUs is started for the run and shut down after it. A Ray already
  initialised in this process (``ray.init(...)`` by the caller, with whatever
  ``runtime_env`` it needs) is used as it is and left running. Every node needs the same
  trajslam-bench (and the packages of any plugin agent) installed: each task checks that
  its worker runs the same code as the driver, and refuses to score otherwise.
* **Weights**: an agent with weights (a learned baseline) is shipped once through Ray's
  object store: the driver puts its files' bytes there once per run (``ray.put``), every
  task of that agent references them, and a worker writes them to a content-addressed
  folder under its node's temporary directory and builds the agent from there, once.
* **Isolation**: a task runs the agent under test in a process of its own, as a local
  worker does (:mod:`~trajslam_bench.bench.agent_process`), with the run's decision time
  limit on each call; the episode time limit is the local backend's only.
* **Failures**: records are appended to the store in the driver as tasks finish, so an
  interrupted run resumes as with the local backend. An agent that raises (or returns NaN,
  or a wrongly shaped action) is a ``"failed"`` record, not a retry. A worker process that
  dies (or a node that is lost) costs its unfinished batch, which Ray runs again (its
  ``max_retries`` for system failures); a batch that dies ``retries + 1`` times is split
  into single episodes, so the culprit is found and recorded as failed while the others
  finish.

Ray is an optional dependency: ``pip install "trajslam-bench[ray]"``.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any, overload
from collections.abc import Callable, Iterator, Mapping, Sequence

from trajslam_bench.bench.worker import (DECISION_TIMEOUT_S, EpisodeTask, default_workers, failed_record, run_batch,
                                         spec_key)
from trajslam_bench.bench.records import EpisodeRecord
from trajslam_bench.fingerprint import code_fingerprint
from trajslam_bench.bench.tracks import Track
from trajslam_bench.registry import AgentSpec

__all__ = ["INSTALL_HINT", "import_ray", "ray_session", "run_batches", "ship_agent", "code_fingerprint"]

INSTALL_HINT = 'the Ray backend needs Ray; install it with: pip install "trajslam-bench[ray]"'

_IN_FLIGHT_PER_CPU = 4
"""Batches submitted ahead per cluster CPU: enough to keep every worker busy, few enough to
keep a 100-seed run's task table small."""


def import_ray():
    """The ``ray`` module.

    Raises:
        ImportError: Ray is not installed (the message says how to install it).
    """
    try:
        import ray
    except ImportError as exc:
        raise ImportError(INSTALL_HINT) from exc
    return ray


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray, ready for tasks, for the duration of the ``with`` block; yields the ``ray`` module.

    Args:
        address: a running cluster (``"HOST:PORT"``, ``"auto"``, ``"ray://HOST:10001"``);
            default ``$RAY_ADDRESS``. Without either, a local instance is started and shut
            down on leaving the block.
        num_cpus: CPUs of a local instance (default: the CPUs this process may use);
            a cluster has its own.

    A Ray already initialised in this process is used as it is and left running.
    """
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address:
        ray.init(address=address, logging_level=logging.WARNING)
    else:
        ray.init(num_cpus=int(num_cpus or default_workers()), include_dashboard=False,
                 logging_level=logging.WARNING)
    try:
        yield ray
    finally:
        ray.shutdown()


# ---------------------------------------------------------------------------- the code a worker runs
class CodeMismatch(RuntimeError):
    """A Ray worker runs other trajslam-bench code than the driver (its numbers would differ)."""


# ---------------------------------------------------------------------------- shipping weights
def _files_of(spec: AgentSpec) -> list[Path]:
    """The files a learned agent reads: its weights, and the files its factory's arguments name."""
    paths = [Path(spec.weights)] if spec.weights else []
    paths += [Path(v) for v in spec.kwargs.values() if isinstance(v, (str, os.PathLike)) and Path(v).is_file()]
    out: list[Path] = []
    for p in paths:
        if p.resolve() not in {q.resolve() for q in out}:
            out.append(p)
    return out


def ship_agent(ray, spec: AgentSpec | None):
    """An object-store reference to the bytes of ``spec``'s files, or ``None`` when it reads none.

    Only learned agents (``learned`` or ``weights`` set) are shipped; other agents are
    built from code alone.
    """
    if spec is None or not (spec.learned or spec.weights):
        return None
    files = {str(p): p.read_bytes() for p in _files_of(spec)}
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(Path(name).name.encode() + b"\0" + files[name] + b"\0")
    return ray.put({"sha256": h.hexdigest(), "files": files})


_LOCALISED: dict[tuple, AgentSpec] = {}


@overload
def _localised(spec: AgentSpec, payload: dict | None) -> AgentSpec: ...
@overload
def _localised(spec: None, payload: dict | None) -> None: ...
def _localised(spec: AgentSpec | None, payload: dict | None) -> AgentSpec | None:
    """``spec`` reading the shipped files from this node's copy of them (written once)."""
    if spec is None or payload is None:
        return spec
    key = (spec_key(spec), payload["sha256"])
    if key not in _LOCALISED:
        folder = Path(tempfile.gettempdir()) / "trajslam-bench-ray" / payload["sha256"][:24]
        folder.mkdir(parents=True, exist_ok=True)
        here = {}
        for original, data in payload["files"].items():
            local = folder / Path(original).name
            if not local.is_file() or local.stat().st_size != len(data):
                part = local.with_name(f"{local.name}.{os.getpid()}.part")
                part.write_bytes(data)
                os.replace(part, local)  # workers of one node may write the same file at once
            here[original] = str(local)
        kwargs = {k: here.get(str(v), v) if isinstance(v, (str, os.PathLike)) else v for k, v in spec.kwargs.items()}
        _LOCALISED[key] = replace(spec, weights=here.get(str(spec.weights), spec.weights), kwargs=kwargs)
    return _LOCALISED[key]


def _score(track: Track, spec: AgentSpec, pairs: Sequence[tuple[int, int]], partner: AgentSpec | None,
           agent_files: dict | None, partner_files: dict | None, fingerprint: str,
           settings: dict | None = None) -> list[EpisodeRecord]:
    """What a Ray task runs: the episodes ``pairs`` of ``spec`` on ``track`` (their records, in order)."""
    if fingerprint != code_fingerprint():
        import socket

        raise CodeMismatch(f"the Ray worker on {socket.gethostname()} runs other trajslam-bench code (fingerprint "
                           f"{code_fingerprint()}) than the driver ({fingerprint}); install the same version on every "
                           f"node")
    spec = _localised(spec, agent_files)
    partners: dict[tuple[str, str], AgentSpec] | None = (
        None if partner is None else {(partner.level, partner.name): _localised(partner, partner_files)})
    return [r for _, r in run_batch([EpisodeTask(track, spec, int(s), int(k)) for s, k in pairs], partners,
                                    **(settings or {}))]


# ---------------------------------------------------------------------------- the driver
def run_batches(batches: Sequence[Sequence[EpisodeTask]], finished: Callable[[list[tuple[str, EpisodeRecord]]], None],
                partners: Mapping[tuple[str, str], AgentSpec] | None = None, *, address: str | None = None,
                num_cpus: int | None = None, retries: int = 2, isolation: bool = True,
                decision_timeout: float | None = DECISION_TIMEOUT_S) -> None:
    """Run ``batches`` (each of one track and agent) as Ray tasks; ``finished(pairs)`` as each one ends.

    Args:
        batches: the episodes, grouped as the harness groups them.
        finished: called in this process with ``(key, record)`` per episode of a batch.
        partners: the partner agents' specs by ``(level, name)``
            (:func:`~trajslam_bench.bench.worker.partner_specs`); one not given is looked
            up by name in the worker.
        address, num_cpus: where to run (:func:`ray_session`).
        retries: times Ray runs a batch again after its worker died.
        isolation, decision_timeout: as :func:`~trajslam_bench.bench.worker.run_batch`
            (the agent under test in a process of its own, with the time limit of one call).

    Raises:
        CodeMismatch: a worker runs other trajslam-bench code than this process.
        RuntimeError: a task failed outside any episode (a bug in the harness, say).
    """
    if not batches:
        return
    with ray_session(address, num_cpus) as ray:
        from ray.exceptions import RayError, RayTaskError

        remote = ray.remote(_score)
        settings = {"isolation": isolation, "decision_timeout": decision_timeout, "retries": retries}
        fingerprint = code_fingerprint()
        shipped: dict[tuple, Any] = {}
        partners = dict(partners or {})

        def ship(spec):
            if spec is None:
                return None
            key = spec_key(spec)
            if key not in shipped:
                shipped[key] = ship_agent(ray, spec)
            return shipped[key]

        queue = [list(b) for b in batches]
        queue.reverse()  # popped from the end: in the harness's order
        pending: dict[Any, list[EpisodeTask]] = {}

        def submit(batch):
            track, spec = batch[0].track, batch[0].agent
            partner = partners.get((track.partner_level, track.partner))
            ref = remote.options(num_cpus=1, max_retries=max(0, int(retries)), retry_exceptions=False).remote(
                track, spec, [(t.seed, t.episode) for t in batch], partner, ship(spec), ship(partner), fingerprint,
                settings)
            pending[ref] = batch

        def refill():
            cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
            while queue and len(pending) < _IN_FLIGHT_PER_CPU * cpus:
                submit(queue.pop())

        try:
            refill()
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    batch = pending.pop(ref)
                    try:
                        records = ray.get(ref)
                    except RayTaskError as exc:  # an error outside the episodes (those become records)
                        cause = getattr(exc, "cause", None)
                        if isinstance(cause, CodeMismatch):
                            raise CodeMismatch(str(cause)) from None
                        raise RuntimeError(f"a Ray task of {batch[0].agent.level}-level agent "
                                           f"{batch[0].agent.name!r} on {batch[0].track.name} failed: {exc}") from exc
                    except RayError as exc:  # the worker (or its node) died, ``retries`` times over
                        if len(batch) > 1:
                            queue.extend([t] for t in reversed(batch))
                        else:
                            reason = f"the worker process running it died {retries + 1} times ({type(exc).__name__})"
                            finished([(t.key, failed_record(t, reason)) for t in batch])
                        continue
                    finished([(t.key, r) for t, r in zip(batch, records, strict=False)])
                refill()
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
