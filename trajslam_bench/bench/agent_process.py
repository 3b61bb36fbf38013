"""The agent under test, guarded: its calls checked and timed, and (unprivileged) in a process of its own.

A worker of the harness holds the :class:`~trajslam_bench.envs.episode.Episode`, and with it
the ground truth (the arena, the true pose, the true landmarks). An agent running in that
process could find the truth whatever its :class:`~trajslam_bench.contract.DecisionContext`
leaves out (``gc.get_objects()``, the call stack, module globals), so an agent that is not
registered ``privileged`` runs in its own process instead (:class:`IsolatedAgent`):

* the process is *spawned* (a fresh interpreter, never a fork of the worker), so it never
  holds the episode's memory; it is started once per agent per worker and reused for every
  episode (``reset(seed)`` is forwarded), so start-up (imports, loading weights) is paid once;
* each decision sends it the observation and the :class:`DecisionContext` built for it
  (pickled: no truth, no episode), with the context's placement cache and, in place of its
  clearance map, a :class:`~trajslam_bench.planning.collision.BorrowedClearanceMap` so
  :meth:`DecisionContext.sensing_location` and :meth:`DecisionContext.predict_collision`
  work there as in the worker: a distance table the agent's queries need is computed by the
  episode's own map, over the box the map would compute in place, and sent over, so the
  episode holds the same tables afterwards as if the agent had queried it in place, each is
  computed once, and nothing the agent sends is taken for a table. The placement cache does
  not come back (the episode recomputes what it needs, to the same numbers, and an agent
  cannot plant entries in it);
* the process's address space is capped (:data:`MAX_MEMORY_BYTES` by default): an agent
  allocating past it fails its episode, not the machine;
* replies are plain JSON (never unpickled: the agent's process is the agent's to control),
  at most :data:`MAX_REPLY_BYTES`;
* an exception (``SystemExit`` included) is a failed episode naming it; a call over the
  decision time limit (enforced where it is made, ``conn.poll(timeout)``) or the death of
  the process (``os._exit``, a crash, a kill) likewise; after any failure the process is
  started afresh for the next episode. The process ends with its worker, even after
  ``kill -9`` (:func:`die_with_parent`).

:class:`Guarded` wraps either kind of agent (in-process or :class:`IsolatedAgent`) and checks
every action before the loop uses it.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import socket
import subprocess
import sys
import time
import warnings
from dataclasses import replace
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from trajslam_bench.agent_host import MESSAGE_CHARS, SharedTables, code_fingerprint, die_with_parent, one_thread
from trajslam_bench.contract import ACTION_DIMS, Agent, DecisionContext
from trajslam_bench.planning.collision import ClearanceMap
from trajslam_bench.registry import AgentSpec

__all__ = ["AgentFailure", "AgentDied", "Guarded", "IsolatedAgent", "isolable", "failure_from", "die_with_parent",
           "exit_reason", "one_thread", "START_TIMEOUT_S", "MAX_REPLY_BYTES", "MAX_MEMORY_BYTES", "AGENT_MEMORY_ENV",
           "agent_memory_limit"]

START_TIMEOUT_S = 120.0
"""Limit (s) on starting an agent's process (a fresh interpreter and its imports), before
building the agent, which has the decision time limit of its own. Spawning on a loaded
machine takes seconds, importing torch more."""

MAX_REPLY_BYTES = 1 << 20
"""Largest reply read from an agent's process; a longer one is a failure."""

_BACKSTOP_S = 5.0
"""How long after an isolated call's own limit the supervising parent kills the worker
(a reply that starts but never ends)."""

MAX_MEMORY_BYTES = 4 << 30
"""Default cap on an isolated agent's address space (4 GiB): an agent that allocates past it
fails its episode (``MemoryError``) instead of exhausting the machine. A run can change it
(``--agent-memory``, or :data:`AGENT_MEMORY_ENV`)."""

AGENT_MEMORY_ENV = "TRAJSLAM_BENCH_AGENT_MEMORY"
"""Environment variable: the cap on each isolated agent's address space in GiB (``0``: none).
The workers (Ray's included) start the agents' processes, so they read it from the environment."""


def agent_memory_limit() -> int | None:
    """The cap on an isolated agent's address space in bytes (``None``: none): :data:`AGENT_MEMORY_ENV`, else
    :data:`MAX_MEMORY_BYTES`.

    Raises:
        ValueError: the variable is not a number of GiB.
    """
    raw = os.environ.get(AGENT_MEMORY_ENV, "").strip()
    if not raw:
        return MAX_MEMORY_BYTES
    try:
        gib = float(raw)
    except ValueError:
        raise ValueError(f"{AGENT_MEMORY_ENV}={raw!r}: need a number of GiB (0: no cap)") from None
    if not gib >= 0:
        raise ValueError(f"{AGENT_MEMORY_ENV}={raw!r}: need a number of GiB >= 0 (0: no cap)")
    return None if gib == 0 else int(gib * (1 << 30))


class AgentFailure(RuntimeError):
    """The agent under test misbehaved (raised, or returned NaN or a wrongly shaped action)."""


class AgentDied(AgentFailure):
    """The agent's own process ended during a call; the harness retries the episode like a dead worker's."""


# In a supervised worker: the monotonic deadline of the agent's current call (0.0 outside
# one), in memory the parent reads to enforce the time limit
_clock: Any = None
_decision_timeout: float | None = None
_in_worker = False


def enter_worker(clock, decision_timeout: float | None) -> None:
    """Mark this process as a supervised worker whose parent watches ``clock``."""
    global _clock, _decision_timeout, _in_worker
    _clock, _decision_timeout, _in_worker = clock, decision_timeout, True


def contained(exc: BaseException) -> bool:
    """Whether the harness turns ``exc`` into a failed record rather than stopping."""
    # the user's Ctrl-C must still stop an in-process run; a worker ignores SIGINT, so there
    # any KeyboardInterrupt is the agent's own
    return _in_worker or not isinstance(exc, KeyboardInterrupt)


def failure_from(exc: BaseException, prefix: str) -> AgentFailure:
    """``exc`` as the failure of an episode (``"PREFIX Type: message"``); an exception the
    harness must not contain (:func:`contained`) is raised again instead."""
    if not contained(exc):
        raise exc
    return AgentFailure(f"{prefix} {type(exc).__name__}: {exc}")


class Timed:
    """Marks a call into the agent in the deadline clock the supervising parent watches.

    Args:
        limit: the call's own limit (``None``: the decision time limit). An isolated call
            enforces its limit itself; the parent's deadline is then :data:`_BACKSTOP_S` later.
    """

    def __init__(self, limit: float | None = None) -> None:
        self.limit = limit

    def __enter__(self) -> None:
        if _clock is not None:
            limit = _decision_timeout if self.limit is None else self.limit + _BACKSTOP_S
            _clock.value = 0.0 if limit is None else time.monotonic() + limit

    def __exit__(self, *exc) -> None:
        if _clock is not None:
            _clock.value = 0.0


class Guarded(Agent):
    """The agent under test, with its actions checked before the loop uses them."""

    def __init__(self, inner: Agent, privileged: bool = False) -> None:
        self.inner, self.level, self.name = inner, inner.level, inner.name
        self.privileged = bool(privileged)  # the registry's declaration, not the agent's own say
        # an isolated agent times its own calls
        self._timed = not isinstance(inner, IsolatedAgent)

    def _call(self, what: str, fn, *args):
        try:
            if not self._timed:
                return fn(*args)
            with Timed():
                return fn(*args)
        except AgentFailure:
            raise
        except BaseException as exc:
            raise failure_from(exc, f"{what}() raised") from exc

    def reset(self, seed: int | None = None) -> None:
        self._call("reset", self.inner.reset, seed)

    def act(self, observation, context=None) -> np.ndarray:
        action = self._call("act", self.inner.act, observation, context)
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


def isolable(spec: AgentSpec) -> bool:
    """Whether the harness runs ``spec`` in a process of its own.

    Every agent that is not privileged, except one whose factory is defined in the script
    that runs (module ``__main__``): a new interpreter cannot import that, and running the
    script again there would redo its work. Such an agent is the script author's own code
    and runs in the worker, with a warning.
    """
    if spec.privileged:
        return False
    factory = spec.factory
    if not isinstance(factory, str) and getattr(factory, "__module__", None) == "__main__":
        if spec.name not in _WARNED:
            _WARNED.add(spec.name)
            warnings.warn(f"{spec.level}-level agent {spec.name!r} is defined in __main__, so it runs beside the "
                          f"episode, not in a process of its own; put it in a module to isolate it", RuntimeWarning,
                          stacklevel=2)
        return False
    return True


_WARNED: set[str] = set()


def exit_reason(code: int | None) -> str:
    """A process's exit code in words (``"exit code 3"``, ``"killed by signal SIGKILL"``)."""
    if code is None:
        return "no exit status"
    if code < 0:
        try:
            return f"killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _spec_bytes(spec: AgentSpec) -> bytes:
    """The spec pickled for the agent's process: by reference, or by value where it must be.

    A class that reached this process by value (a Ray task's agent from a module its
    workers cannot import) cannot be pickled by reference; cloudpickle (a dependency of
    Stable-Baselines3 and Ray) sends it by value, and plain ``pickle`` loads that.
    """
    try:
        return pickle.dumps(spec, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, AttributeError, TypeError):
        import cloudpickle  # type: ignore[import-untyped]

        return cloudpickle.dumps(spec, protocol=pickle.HIGHEST_PROTOCOL)


def _map_state(context: DecisionContext | None) -> tuple[DecisionContext | None, dict | None]:
    """The context to send, without its clearance map, and what the agent's copy of the map needs.

    The map's grid is the context's grid, so it is not sent twice; its distance tables are
    not sent at all: the agent's copy asks for those its queries need, when they need them
    (most decisions of most agents need none).
    """
    cmap = None if context is None else context.clearance_map
    if context is None or cmap is None:
        return context, None
    return replace(context, clearance_map=None), {"horizon": cmap.horizon, "gap_px": cmap.gap_px,
                                                  "reach": cmap.reach, "around": cmap.around,
                                                  "region": cmap.region}


def grid_change(grid: np.ndarray, before: np.ndarray | None) -> tuple | None:
    """``grid`` as the cells that differ from ``before`` ``(flat indices, values)``, when that is smaller.

    Between two decisions a trajectory's scans change a few percent of the grid (measured:
    16,000 of 384,400 cells on ``landmarks-15-high``, the median), so sending those instead
    of the grid keeps a decision's message under the socket's buffer, one write that does
    not wait for the agent's process to read. ``None``: send the whole grid.
    """
    if before is None or before.shape != grid.shape or before.dtype != grid.dtype:
        return None
    changed = np.flatnonzero(grid.ravel() != before.ravel())
    if changed.size * 5 >= grid.size:
        return None
    return changed.astype(np.int32), grid.ravel()[changed]


def _answer(cmap: ClearanceMap | None, fields: dict) -> tuple:
    """The episode's map's answer to a table request from the agent's copy of it.

    The tables are always the episode's own, computed here from its own grid over a box
    checked to lie in the grid; the agent only chooses the box, as its queries would in
    place.

    Raises:
        AgentFailure: the request is malformed, or there is no map or no table to send.
    """
    request, box = fields.get("request"), fields.get("box")
    if cmap is None:
        raise AgentFailure(f"act() asked for clearance tables ({request!r}) without a clearance map")
    if request == "cover":
        spec = cmap.spec
        ok = (isinstance(box, list) and len(box) == 4 and all(type(v) is int for v in box)
              and 0 <= box[0] < box[2] <= spec.width and 0 <= box[1] < box[3] <= spec.height)
        if not ok:
            raise AgentFailure(f"act() asked for clearance tables over a malformed box {str(box)[:80]}")
        cmap.cover(box)
    elif request not in ("occupied", "unknown"):
        raise AgentFailure(f"act() sent an unknown request {str(request)[:80]!r}")
    if cmap.region is None:
        raise AgentFailure(f"act() asked for the {request} table of a clearance map that has none yet")
    return cmap.tables(unknown=request == "unknown")


_CHILD = "import sys; from trajslam_bench.agent_host import agent_main; agent_main(int(sys.argv[1]))"


class IsolatedAgent(Agent):
    """An agent that runs in a spawned process of its own; this object stands in for it in the worker.

    The process starts here, but its start-up and build replies are read by the first call
    (:meth:`reset`), so the worker builds its episode while the agent's interpreter imports.

    Args:
        spec: the agent's registry entry (built in the agent's process).
        timeout: seconds each call (build, ``reset``, ``act``) may take (``None``: no limit).
        max_memory: the cap on the process's address space in bytes (``0``: none; default
            :func:`agent_memory_limit`). An agent allocating past it fails: ``MemoryError``
            in its call, or its process ends (then :class:`AgentDied` names the cap).

    Raises:
        AgentFailure: from :meth:`reset` and :meth:`act`: the agent raised, ran over the
            time limit or could not be built (:class:`AgentDied`: its process ended).
    """

    def __init__(self, spec: AgentSpec, timeout: float | None, max_memory: int | None = None) -> None:
        super().__init__()
        self.spec, self.timeout = spec, timeout
        self.max_memory = agent_memory_limit() if max_memory is None else (int(max_memory) or None)
        self.level, self.name, self.privileged = spec.level, spec.name, False
        self._proc: Any = None
        self._conn: Any = None
        self._starting = False
        self._grid: np.ndarray | None = None  # the last grid the process was sent
        self._tables: SharedTables | None = None
        self._start()

    def _start(self) -> None:
        # a fresh interpreter of its own (not multiprocessing's spawn, which would run the
        # user's main script again), connected by a socket pair
        ours, theirs = socket.socketpair()
        if self._tables is None:
            self._tables = SharedTables()
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", _CHILD, str(theirs.fileno())], pass_fds=(theirs.fileno(), self._tables.fd),
                close_fds=True,
                env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)})
        finally:
            theirs.close()
        self._conn = Connection(os.dup(ours.fileno()))
        ours.close()
        self._conn.send((list(sys.path), os.getcwd(), code_fingerprint(), self.max_memory,
                         (self._tables.fd, self._tables.size)))
        self._conn.send_bytes(_spec_bytes(self.spec))
        self._starting = True
        self._grid = None

    def _ready(self) -> None:
        """Start the process if it is not running, and wait until the agent is built."""
        if self._proc is None:
            self._start()
        if self._starting:
            self._reply("start-up", START_TIMEOUT_S if self.timeout is not None else None)
            self._reply("build", self.timeout)
            self._starting = False

    def close(self, kill: bool = False) -> None:
        """End the agent's process (a fresh one starts on the next :meth:`reset`).

        Args:
            kill: at once, rather than asking it to stop and waiting a second.
        """
        if self._proc is None:
            return
        if not kill:
            try:
                self._conn.send(None)
                self._proc.wait(1)
            except (OSError, subprocess.TimeoutExpired):
                pass
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait(5)
        self._conn.close()
        self._proc = self._conn = None
        self._starting = False
        if self._tables is not None:
            self._tables.close()  # a fresh process gets a fresh file
            self._tables = None

    def _fail(self, error: AgentFailure) -> AgentFailure:
        self.close(kill=True)  # whatever state the agent was left in, the next episode starts afresh
        return error

    def _reply(self, what: str, limit: float | None, cmap: ClearanceMap | None = None) -> dict:
        """The process's reply to the call ``what``, serving its clearance-table requests meanwhile."""
        with Timed(limit):
            deadline = None if limit is None else time.monotonic() + limit
            while True:
                fields = self._message(what, limit, deadline)
                if what != "act" or "request" not in fields:
                    break
                try:
                    region, table = _answer(cmap, fields)
                except AgentFailure as exc:
                    raise self._fail(exc) from None
                answer = (region, table if self._tables is None else self._tables.put(table))
                try:
                    self._conn.send(answer)
                except OSError:
                    pass  # the process is gone: the next read says how
        if "error" in fields:
            raise self._fail(AgentFailure(str(fields["error"])[:MESSAGE_CHARS]))
        return fields

    def _message(self, what: str, limit: float | None, deadline: float | None) -> dict:
        try:
            ready = self._conn.poll(None if deadline is None else max(0.0, deadline - time.monotonic()))
        except (EOFError, OSError):
            ready = True
        if not ready:
            raise self._fail(AgentFailure(
                f"one call into it ({what}) ran over the decision time limit of {limit:g} s; its process "
                f"was killed" if what != "start-up" else
                f"its process did not start within {limit:g} s; it was killed"))
        try:
            raw = self._conn.recv_bytes(MAX_REPLY_BYTES)
        except (EOFError, OSError):
            raw = None
        if raw is None:
            try:
                code = self._proc.wait(5)
            except subprocess.TimeoutExpired:
                raise self._fail(AgentFailure(f"{what}: its reply was unreadable or over "
                                              f"{MAX_REPLY_BYTES} bytes")) from None
            cap = "" if self.max_memory is None else f"; its memory cap is {self.max_memory / (1 << 30):g} GiB"
            raise self._fail(AgentDied(exit_reason(code) + cap))
        try:
            fields = json.loads(raw)
            if not isinstance(fields, dict):
                raise ValueError("not an object")
        except ValueError as exc:
            raise self._fail(AgentFailure(f"{what}: its process sent an unreadable reply ({exc})")) from None
        return fields

    def _send(self, message) -> None:
        self._ready()
        try:
            self._conn.send(message)
        except OSError:
            pass  # the process is gone: the reply says how

    def reset(self, seed: int | None = None) -> None:
        self._send(("reset", seed))
        self._reply("reset", self.timeout)

    def act(self, observation: dict[str, np.ndarray], context: DecisionContext | None = None) -> np.ndarray:
        if context is not None and context.truth is not None:
            raise ValueError("an isolated agent is never sent the truth")
        sent, state = _map_state(context)
        change = None
        if sent is not None:
            grid = sent.grid
            change = grid_change(grid, self._grid)
            if change is not None:
                sent = replace(sent, grid=None)  # type: ignore[arg-type]  # the process rebuilds it from its last one
            self._grid = grid.copy()
        self._send(("act", observation, sent, state, change))
        fields = self._reply("act", self.timeout, None if context is None else context.clearance_map)
        shape = tuple(int(n) for n in fields.get("shape", ()))
        if fields.get("action") is None:
            n = ACTION_DIMS[self.level]
            raise self._fail(AgentFailure(f"act() returned an action of shape {shape}; a {self.level}-level action "
                                          f"is ({n},)"))
        return np.array(fields["action"], dtype=float).reshape(shape)
