"""Where an episode's time goes: named stopwatches summed over a run.

One :class:`Timings` per part of the loop (the episode's filter, mapper and planning; the
world's physics and sensing). The runner records what each part added over one episode
(``timings_s`` of a record); wall times never enter a score.
"""

from __future__ import annotations

import time
from types import TracebackType

__all__ = ["Timings"]

_clock = time.perf_counter


class _Stopwatch:
    """The ``with`` block of :meth:`Timings.timed`.

    A plain class rather than ``contextlib.contextmanager``: the loop enters five of these
    every control tick, and a generator-based one costs four times as much.
    """

    __slots__ = ("timings", "name", "t0")

    def __init__(self, timings: Timings, name: str) -> None:
        self.timings, self.name = timings, name

    def __enter__(self) -> None:
        self.t0 = _clock()

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.timings[self.name] += _clock() - self.t0


class Timings(dict[str, float]):
    """Seconds spent per named part, a plain ``dict`` of floats to read and copy."""

    def __init__(self, *names: str) -> None:
        super().__init__(dict.fromkeys(names, 0.0))

    def timed(self, name: str) -> _Stopwatch:
        """Add the time the ``with`` block takes to ``name`` (also when it raises)."""
        return _Stopwatch(self, name)
