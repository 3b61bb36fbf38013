"""What sets the coverage of random sensing locations: one setting changed at a time.

The thesis's random high level reached 58.7 % coverage among 15 random landmarks (its
Table 5.5, 20 episodes on each of the five test seeds); the suite's ``random`` on
``landmarks-15-high`` reaches far less. The thesis does not state its arena's size. This
module runs ``random`` with ``shortest-path`` (straight lines, as the thesis trained its high
level with) on ``landmarks-15`` and on variants that each change one setting: the arena's
size, the episode's length, the distance range of a sensing location, the LIDAR and landmark
range, the follower's turn-on-the-spot rule and the placement's safety margin.

``python -m trajslam_bench.bench.random_coverage [--episodes N]`` prints the table.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from trajslam_bench.bench.runner import run_protocol
from trajslam_bench.envs.episode import EpisodeConfig
from trajslam_bench.planning.safety import SafetyConfig
from trajslam_bench.planning.sensing import SensingConfig
from trajslam_bench.seeding import TEST_SEEDS
from trajslam_bench.world.scenarios import Scenario
from trajslam_bench.world.scenarios.landmarks import SIZE, build

__all__ = ["CoverageRow", "variants", "random_coverage", "format_table"]

THESIS_RANDOM_COVERAGE = 58.7
"""The thesis's random sensing locations, 15 random landmarks (Table 5.5), percent."""


@dataclass(frozen=True)
class CoverageRow:
    """Coverage of one variant: mean and per-seed means (percent), and the collision rate."""

    variant: str
    coverage: float
    per_seed: tuple[float, ...]
    collided: float


def _arena(size: float) -> Scenario:
    name = f"landmarks-15-{size:g}m"
    return Scenario(name, partial(build, n_landmarks=15, name=name, size=size), 1, True,
                    f"15 random landmarks in a {size:g} m box")


def variants() -> dict[str, EpisodeConfig]:
    """The suite's ``landmarks-15`` episode and each one-setting variant of it, by label."""
    base = EpisodeConfig(scenario="landmarks-15")
    wide = 1.0
    return {
        f"suite ({SIZE:g} m arena, 0.6 m range)": base,
        **{f"arena {s:g} m": replace(base, scenario=_arena(s)) for s in (2.5, 2.0, 1.5)},
        f"{2 * base.n_trajectories} trajectories": replace(base, n_trajectories=2 * base.n_trajectories),
        "distance 0.3 to 0.5 m": replace(base, sensing=replace(base.sensing, d_min=0.3)),
        f"LIDAR and landmark range {wide:g} m (distance up to {wide - 0.1:g} m)": replace(
            base, lidar=replace(base.lidar, max_range=wide),
            sensing=SensingConfig(d_min=base.sensing.d_min, d_max=wide - 0.1, max_range=wide)),
        "no turn on the spot": replace(base, rotate=None),
        "thesis margin (0.1 m from the centre)": replace(base, safety=SafetyConfig(clearance=0.0, robot_radius=0.1)),
    }


def random_coverage(configs: dict[str, EpisodeConfig] | None = None, seeds: Iterable[int] = TEST_SEEDS,
                    episodes: int = 4) -> list[CoverageRow]:
    """Run ``random`` + ``shortest-path`` ``episodes`` times per seed on each configuration."""
    seeds = list(seeds)
    rows = []
    for label, config in (configs or variants()).items():
        records = run_protocol(config, "random", "shortest-path", seeds, episodes)
        cov = np.array([r.coverage for r in records], float).reshape(len(seeds), episodes)
        collided = float(np.mean([bool(r.collided) for r in records]))
        rows.append(CoverageRow(label, float(cov.mean()), tuple(float(c) for c in cov.mean(axis=1)), collided))
    return rows


def format_table(rows: list[CoverageRow]) -> str:
    """A Markdown table of the rows, with the thesis's figure as the last line."""
    lines = ["| variant | coverage (%) | per seed | collided |", "|---|---|---|---|"]
    for r in rows:
        seeds = ", ".join(f"{c:.1f}" for c in r.per_seed)
        lines.append(f"| {r.variant} | {r.coverage:.1f} | {seeds} | {100 * r.collided:.0f} % |")
    lines.append(f"| thesis, random sensing locations (Table 5.5) | {THESIS_RANDOM_COVERAGE} | | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=4, help="episodes per test seed (default 4)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    print(format_table(random_coverage(episodes=args.episodes)))


if __name__ == "__main__":
    main()
