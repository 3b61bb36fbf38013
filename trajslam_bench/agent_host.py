"""The process an isolated agent runs in: build it, then answer its worker's calls.

The worker side is :class:`~trajslam_bench.bench.agent_process.IsolatedAgent`. This module
is what the agent's fresh interpreter imports first, so it imports as little as it can: the
agent's own modules and the contract's types come with the agent's spec and the first
context, not with the benchmark's harness (which would add the episode, the filter and the
physics to every start-up).

The conversation over the socket pair, after the start-up message:

* worker to agent (pickled: the agent trusts its worker): ``("reset", seed)``;
  ``("act", observation, context, map_state, change)`` (the context without its clearance
  map; ``map_state`` the map's settings and current box, see :func:`borrowed_map`;
  ``change``, when not ``None``, the cells of the grid that differ from the last grid sent,
  and the context's grid is then ``None``); the answer to a table request
  ``(region, table)``, the table either itself or ``("shared", shape)``: written to the
  start of the file both processes map (its descriptor comes with the start-up message);
  ``None`` to stop;
* agent to worker (JSON, never unpickled there): the reply to a call; or, inside ``act``,
  a table request ``{"request": "cover" | "occupied" | "unknown", "box": [...]}``, which the
  worker's own map answers (:class:`~trajslam_bench.planning.collision.BorrowedClearanceMap`).
"""

from __future__ import annotations

import json
import mmap
import os
import pickle
import resource
import signal
import sys
import threading
import time
from dataclasses import replace
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from trajslam_bench.fingerprint import code_fingerprint

__all__ = ["agent_main", "borrowed_map", "code_fingerprint", "die_with_parent", "one_thread", "limit_memory",
           "MESSAGE_CHARS", "SharedTables", "SHARED_TABLE_BYTES"]

MESSAGE_CHARS = 2000
"""Longest error message an agent's process sends (and its worker keeps)."""

SHARED_TABLE_BYTES = 16 << 20
"""Size of the buffer an isolated agent's process reads its distance tables from (sparse: only
what is written takes memory). A table of a larger grid goes over the socket instead."""


class SharedTables:
    """A file both processes map: the worker writes a table there, the agent's process copies it out.

    A table of a large map is hundreds of kilobytes, several times a socket's buffer: sent
    through the socket, each one takes several switches between the two processes, which a
    busy machine makes slow. The worker only ever writes here (it never reads what the agent's
    process could have written), and what it writes is a table of the context's own grid.
    """

    def __init__(self, size: int = SHARED_TABLE_BYTES) -> None:
        import tempfile

        memfd = getattr(os, "memfd_create", None)
        if memfd is not None:
            self.fd = memfd("trajslam-bench tables")
        else:
            with tempfile.TemporaryFile() as fh:
                self.fd = os.dup(fh.fileno())
        os.ftruncate(self.fd, size)
        self.size = size
        self.map = mmap.mmap(self.fd, size)

    def put(self, table: np.ndarray):
        """``table`` itself, or where it now lies in the shared file (``("shared", shape)``)."""
        if table.nbytes > self.size or table.dtype != np.float32:
            return table
        np.frombuffer(self.map, np.float32, count=table.size).reshape(table.shape)[...] = table
        return ("shared", list(table.shape))

    def close(self) -> None:
        self.map.close()
        os.close(self.fd)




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


def one_thread() -> None:
    """One compute thread for torch and BLAS in this process.

    The workers share the CPUs out already: a learned agent's torch spreading each one
    over every core as well oversubscribes them; and an agent in a process of its own
    computes with the one thread it would have had in the worker."""
    os.environ["OMP_NUM_THREADS"] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def limit_memory(max_bytes: int | None) -> None:
    """Cap this process's address space at ``max_bytes`` (``None``: no cap).

    An allocation past it fails in the agent (``MemoryError``, or the process ends), which
    the worker turns into a failed episode, instead of the machine swapping or the kernel
    killing a worker. Never raises the current limit.
    """
    if max_bytes is None:
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = int(max_bytes) if hard == resource.RLIM_INFINITY else min(int(max_bytes), hard)
    if soft == resource.RLIM_INFINITY or cap < soft:
        resource.setrlimit(resource.RLIMIT_AS, (cap, hard))


def _described(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"[:MESSAGE_CHARS]


def borrowed_map(context, state: dict | None, fetch):
    """``context`` with a clearance map that asks the worker's map for its tables (``state``: see ``_map_state``)."""
    if context is None or state is None:
        return context
    from trajslam_bench.planning.collision import BorrowedClearanceMap

    around = state.get("around")
    cmap = BorrowedClearanceMap(context.grid, context.grid_spec, state["horizon"], state["gap_px"], state["reach"],
                                state["region"], fetch, None if around is None else tuple(around))
    return replace(context, clearance_map=cmap)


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
        # the worker's import path first: the spec may name modules only it finds
        path, cwd, fingerprint, max_memory, (tables_fd, tables_size) = conn.recv()
        tables = mmap.mmap(tables_fd, tables_size)
        sys.path[:] = path
        os.chdir(cwd)
        limit_memory(max_memory)
        if fingerprint != code_fingerprint():
            reply(error=f"could not be built: its process imported other trajslam-bench code (fingerprint "
                        f"{code_fingerprint()}) than its worker ({fingerprint}): the package changed during the run")
            return
        spec = pickle.loads(conn.recv_bytes())  # imports a factory given as a class: start-up, not building
        spec.resolve()  # and one given by path (the agent's modules): start-up too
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
    _serve(conn, agent, reply, tables)


def _serve(conn: Connection, agent: Any, reply, tables: mmap.mmap) -> None:
    def receive():
        try:
            return conn.recv()
        except (EOFError, OSError):  # the worker is gone
            os._exit(1)

    def fetch(request: str, box):
        reply(request=request, box=box)
        region, table = receive()
        if isinstance(table, tuple) and table[0] == "shared":  # in the shared file: copied out before the next
            shape = tuple(table[1])
            table = np.frombuffer(tables, np.float32, count=int(np.prod(shape))).reshape(shape).copy()
        return region, table

    grid = np.zeros((0, 0), np.uint8)  # the last grid sent, the base of the next one's changes (the agent gets copies)
    while True:
        message = receive()
        if message is None:
            return
        what, *args = message
        context = None
        try:
            if what == "reset":
                agent.reset(*args)
                reply()
                continue
            observation, context, state, change = args
            if context is not None:
                if change is not None:
                    grid.ravel()[change[0]] = change[1]  # a first grid comes whole
                else:
                    grid = context.grid
                context = borrowed_map(replace(context, grid=grid.copy()), state, fetch)
            action = agent.act(observation, context)
        except BaseException as exc:
            reply(error=f"{what}() raised {_described(exc)}")
            continue
        finally:
            if context is not None and hasattr(context.clearance_map, "release"):
                context.clearance_map.release()  # the worker answers tables only during this call
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            reply(error=f"act() returned {type(action).__name__}, not a numeric array")
            continue
        # a huge array is refused by its shape, not sent
        reply(shape=list(a.shape), action=a.tolist() if a.size <= 16 else None)
