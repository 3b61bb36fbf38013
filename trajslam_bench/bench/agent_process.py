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
  (pickled: no truth, no episode), with the context's clearance map and placement cache,
  so :meth:`DecisionContext.sensing_location` and :meth:`DecisionContext.predict_collision`
  work there as in the worker. The box of the map the agent's queries computed comes back
  and the worker's map computes the same box, so the episode's own later queries see the
  same distance tables as if the agent had queried them in place; the placement cache does
  not come back (the episode recomputes what it needs, to the same numbers, and an agent
  cannot plant entries in it);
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
import threading
import time
import warnings
from dataclasses import replace
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from trajslam_bench.contract import ACTION_DIMS, Agent, DecisionContext
from trajslam_bench.planning.collision import ClearanceMap
from trajslam_bench.registry import AgentSpec

__all__ = ["AgentFailure", "AgentDied", "Guarded", "IsolatedAgent", "isolable", "die_with_parent", "exit_reason",
           "one_thread", "START_TIMEOUT_S", "MAX_REPLY_BYTES"]

START_TIMEOUT_S = 120.0
"""Limit (s) on starting an agent's process (a fresh interpreter and its imports), before
building the agent, which has the decision time limit of its own. Spawning on a loaded
machine takes seconds, importing torch more."""

MAX_REPLY_BYTES = 1 << 20
"""Largest reply read from an agent's process; a longer one is a failure."""

_BACKSTOP_S = 5.0
"""How long after an isolated call's own limit the supervising parent kills the worker
(a reply that starts but never ends)."""

_MESSAGE_CHARS = 2000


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
            if not contained(exc):
                raise
            raise AgentFailure(f"{what}() raised {type(exc).__name__}: {exc}") from exc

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


def die_with_parent() -> None:
    """End this process when the process that started it ends, however it ends."""
    start_ppid = os.getppid()
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass

    # PR_SET_PDEATHSIG is Linux-only and misses a parent that died before it was set; a
    # reparented process has lost its parent either way
    def watch():
        while True:
            if os.getppid() != start_ppid:
                os._exit(1)
            time.sleep(1.0)

    threading.Thread(target=watch, name="trajslam-bench parent watchdog", daemon=True).start()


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


def one_thread() -> None:
    """One compute thread for torch and BLAS in this process.

    The workers share the CPUs out already: a learned agent's torch spreading each one
    over every core as well oversubscribes them; and an agent in a process of its own
    computes with the one thread it would have had in the worker."""
    os.environ["OMP_NUM_THREADS"] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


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


def _fingerprint() -> str:
    # a fresh interpreter imports the package from disk: one edited or reinstalled since the
    # worker started would answer with other code (and other numbers)
    from trajslam_bench.fingerprint import code_fingerprint

    return code_fingerprint()


def _described(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"[:_MESSAGE_CHARS]


def _packed(context: DecisionContext | None) -> tuple[DecisionContext | None, dict | None]:
    """The context to send, its clearance map's state apart: without the map's copy of the grid.

    The map's grid is the context's grid (both copies of the mapper's grid at this tick),
    so it is sent once. The distance tables the map holds travel with it: an agent that
    queries the map would otherwise compute them again (measured: 26 ms a decision of
    ``greedy-uncertainty`` on a loaded machine, against well under 1 ms to send them).
    """
    cmap = None if context is None else context.clearance_map
    if context is None or cmap is None:
        return context, None
    return replace(context, clearance_map=None), {k: v for k, v in vars(cmap).items() if k != "grid"}


def _unpacked(context: DecisionContext | None, cmap_state: dict | None) -> DecisionContext | None:
    if context is None or cmap_state is None:
        return context
    cmap = ClearanceMap.__new__(ClearanceMap)
    vars(cmap).update(cmap_state)
    cmap.grid = context.grid.copy()  # the map's own copy, as in the worker
    return replace(context, clearance_map=cmap)


_CHILD = "import sys; from trajslam_bench.bench.agent_process import agent_main; agent_main(int(sys.argv[1]))"


def agent_main(fd: int) -> None:
    """The agent's process: build the agent, then answer ``reset`` and ``act`` until told to stop.

    Args:
        fd: this end of the socket pair to the worker.
    """
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the run's Ctrl-C is for the harness
    conn = Connection(fd)

    def reply(**fields) -> None:
        conn.send_bytes(json.dumps(fields).encode())

    try:
        path, cwd, fingerprint = conn.recv()  # the worker's import path first: the spec may name modules only it finds
        sys.path[:] = path
        os.chdir(cwd)
        if fingerprint != _fingerprint():
            reply(error=f"could not be built: its process imported other trajslam-bench code (fingerprint "
                        f"{_fingerprint()}) than its worker ({fingerprint}): the package changed during the run")
            return
        spec = pickle.loads(conn.recv_bytes())  # imports a factory given as a class: start-up, not building
        reply(ready=True)
    except (EOFError, OSError):  # the worker is gone
        os._exit(1)
    except BaseException as exc:  # a spec whose factory cannot be imported here
        reply(error=f"could not be built: {_described(exc)}")
        return
    one_thread()
    try:
        agent = spec.build()
    except BaseException as exc:
        reply(error=f"could not be built: {_described(exc)}")
        return
    one_thread()  # building may have imported torch
    reply(name=agent.name, level=agent.level)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):  # the worker is gone
            os._exit(1)
        if message is None:
            return
        what, *args = message
        try:
            if what == "reset":
                agent.reset(*args)
                reply()
                continue
            observation, context = args[0], _unpacked(*args[1:])
            action = agent.act(observation, context)
        except BaseException as exc:
            reply(error=f"{what}() raised {_described(exc)}")
            continue
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            reply(error=f"act() returned {type(action).__name__}, not a numeric array")
            continue
        cmap = None if context is None else context.clearance_map
        region = None if cmap is None else cmap.region
        # a huge array is refused by its shape, not sent
        reply(shape=list(a.shape), action=a.tolist() if a.size <= 16 else None,
              region=None if region is None else [int(v) for v in region])


class IsolatedAgent(Agent):
    """An agent that runs in a spawned process of its own; this object stands in for it in the worker.

    Args:
        spec: the agent's registry entry (built in the agent's process).
        timeout: seconds each call (build, ``reset``, ``act``) may take (``None``: no limit).

    Raises:
        AgentFailure: from the constructor, :meth:`reset` and :meth:`act`: the agent raised,
            ran over the time limit or could not be built (:class:`AgentDied`: its process ended).
    """

    def __init__(self, spec: AgentSpec, timeout: float | None) -> None:
        super().__init__()
        self.spec, self.timeout = spec, timeout
        self.level, self.name, self.privileged = spec.level, spec.name, False
        self._proc: Any = None
        self._conn: Any = None
        self._start()

    def _start(self) -> None:
        # a fresh interpreter of its own (not multiprocessing's spawn, which would run the
        # user's main script again), connected by a socket pair
        ours, theirs = socket.socketpair()
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", _CHILD, str(theirs.fileno())], pass_fds=(theirs.fileno(),), close_fds=True,
                env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)})
        finally:
            theirs.close()
        self._conn = Connection(os.dup(ours.fileno()))
        ours.close()
        self._conn.send((list(sys.path), os.getcwd(), _fingerprint()))
        self._conn.send_bytes(_spec_bytes(self.spec))
        self._reply("start-up", START_TIMEOUT_S if self.timeout is not None else None)
        built = self._reply("build", self.timeout)
        self.name = str(built.get("name", self.spec.name))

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

    def _fail(self, error: AgentFailure) -> AgentFailure:
        self.close(kill=True)  # whatever state the agent was left in, the next episode starts afresh
        return error

    def _reply(self, what: str, limit: float | None) -> dict:
        with Timed(limit):
            try:
                ready = self._conn.poll(limit)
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
                raise self._fail(AgentDied(exit_reason(code)))
        try:
            fields = json.loads(raw)
            if not isinstance(fields, dict):
                raise ValueError("not an object")
        except ValueError as exc:
            raise self._fail(AgentFailure(f"{what}: its process sent an unreadable reply ({exc})")) from None
        if "error" in fields:
            raise self._fail(AgentFailure(str(fields["error"])[:_MESSAGE_CHARS]))
        return fields

    def _send(self, message) -> None:
        if self._proc is None:
            self._start()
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
        self._send(("act", observation, *_packed(context)))
        fields = self._reply("act", self.timeout)
        shape = tuple(int(n) for n in fields.get("shape", ()))
        if fields.get("action") is None:
            n = ACTION_DIMS[self.level]
            raise self._fail(AgentFailure(f"act() returned an action of shape {shape}; a {self.level}-level action "
                                          f"is ({n},)"))
        action = np.array(fields["action"], dtype=float).reshape(shape)
        region = fields.get("region")
        if context is not None and context.clearance_map is not None and region is not None:
            context.clearance_map.cover(region)
        return action
