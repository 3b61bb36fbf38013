"""Where an episode's time goes: named stopwatches summed over a run.

One :class:`Timings` per part of the loop (the episode's filter, mapper and planning; the
world's physics and sensing). The runner records what each part added over one episode
(``timings_s`` of a record); wall times never enter a score.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["Timings"]


class Timings(dict[str, float]):
    """Seconds spent per named part, a plain ``dict`` of floats to read and copy."""

    def __init__(self, *names: str) -> None:
        super().__init__(dict.fromkeys(names, 0.0))

    @contextmanager
    def timed(self, name: str) -> Iterator[None]:
        """Add the time the ``with`` block takes to ``name`` (also when it raises)."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self[name] += time.perf_counter() - t0
