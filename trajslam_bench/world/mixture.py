"""A mixture of scenarios: each seed's arena is one member's arena for that seed.

``get_scenario("wall-1+walls-5+maze")`` is the scenario whose episode of seed ``s`` is
episode ``s`` of one member, drawn from ``s`` alone (uniformly, with a generator of its
own, so the member's arena and noise are exactly those it has on its own). Training on a
mixture shows an agent several kinds of arena within one run::

    trajslam-bench train high wall-1+walls-5+maze --steps 30000 ...

The arena keeps its member's name (records and pictures say which one an episode had);
the mixture's version follows its members' (name, version) pairs, so a changed member
changes it. Members must agree on whether they prescribe sensing locations.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from trajslam_bench.world.arena import Arena
from trajslam_bench.world.errors import ArenaError
from trajslam_bench.world.scenario import Scenario

__all__ = ["MixedScenario", "SEPARATOR", "mixture"]

SEPARATOR = "+"
"""Joins the member names of a mixture: ``wall-1+maze``."""

_DRAW_TAG = 0x6D1C  # the member draw's own stream, apart from every generator the episode uses


def _unused_build(rng: np.random.Generator) -> Arena:  # pragma: no cover - MixedScenario.make never calls it
    raise RuntimeError("a mixture builds its arenas through its members")


@dataclass(frozen=True)
class MixedScenario(Scenario):
    """Scenario whose seed ``s`` gives the arena of seed ``s`` of one of ``members``.

    Attributes:
        members: the member scenarios, in the order of the name.
    """

    members: tuple[Scenario, ...] = field(default=())

    def member_of(self, seed: int | None) -> Scenario:
        """The member that plays the episode of ``seed``."""
        draw = np.random.default_rng([_DRAW_TAG, 0 if seed is None else int(seed)])
        return self.members[int(draw.integers(len(self.members)))]

    def make(self, seed: int | None = 0) -> Arena:
        """The arena of ``seed``: that of :meth:`member_of` for the same seed, bit for bit."""
        return self.member_of(seed).make(seed)


def mixture(members: list[Scenario]) -> MixedScenario:
    """The mixture of ``members`` (at least two, none repeated, none a mixture itself).

    Raises:
        ArenaError: fewer than two members, a repeated or nested one, or members that
            disagree on prescribing sensing locations.
    """
    names = [m.name for m in members]
    if len(members) < 2:
        raise ArenaError(f"a mixture needs at least two scenarios joined by {SEPARATOR!r}, got {names}")
    if len(set(names)) != len(names):
        raise ArenaError(f"a mixture names each scenario once, got {SEPARATOR.join(names)!r}")
    if any(isinstance(m, MixedScenario) for m in members):
        raise ArenaError("a mixture's members are scenarios, not mixtures")
    fixed = {m.name: m.has_fixed_locations for m in members}
    if len(set(fixed.values())) > 1:
        raise ArenaError(f"the members of a mixture must agree on prescribing sensing locations: {fixed}")
    pairs = SEPARATOR.join(f"{m.name}:{m.version}" for m in members)
    version = zlib.crc32(pairs.encode()) % 1_000_000_007 + 1
    return MixedScenario(SEPARATOR.join(names), _unused_build, version, randomized=True,
                         description=f"one of {', '.join(names)} per seed, uniformly", members=tuple(members))
