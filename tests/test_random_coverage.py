"""The random-coverage study: its variants change one setting each, and it runs real episodes."""

from __future__ import annotations

import numpy as np
import pytest

from trajslam_bench.bench.random_coverage import THESIS_RANDOM_COVERAGE, format_table, random_coverage, variants
from trajslam_bench.envs.episode import EpisodeConfig
from trajslam_bench.world import World


def test_each_variant_changes_one_setting_of_the_suite_episode():
    configs = variants()
    base = next(iter(configs.values()))
    assert base == EpisodeConfig(scenario="landmarks-15")
    fields = EpisodeConfig.__dataclass_fields__
    for label, config in list(configs.items())[1:]:
        changed = [f for f in fields if getattr(config, f) != getattr(base, f)]
        assert len(changed) == 1 or set(changed) == {"lidar", "sensing"}, (label, changed)


@pytest.mark.parametrize("size", [2.5, 2.0, 1.5])
def test_arena_variants_have_the_stated_size_and_15_landmarks(size):
    config = variants()[f"arena {size:g} m"]
    world = World(config.scenario)
    world.reset(seed=12)
    extent = np.ptp(world.arena.boundary, axis=0)
    assert np.allclose(extent, size) and len(world.arena.landmarks) == 15


@pytest.mark.slow
def test_a_smaller_arena_gives_random_more_coverage():
    configs = variants()
    labels = [next(iter(configs)), "arena 1.5 m"]
    rows = random_coverage({k: configs[k] for k in labels}, seeds=[12, 98], episodes=1)
    assert [r.variant for r in rows] == labels
    assert all(0.0 <= r.coverage <= 100.0 and len(r.per_seed) == 2 for r in rows)
    assert rows[1].coverage > rows[0].coverage
    table = format_table(rows)
    assert str(THESIS_RANDOM_COVERAGE) in table and "arena 1.5 m" in table
