"""A track's complete episode configuration is pinned: a changed default cannot shift it unseen."""

from __future__ import annotations

from dataclasses import replace

import pytest

from trajslam_bench.bench.tracks import PINNED_DIGESTS, TRACK_VERSION, Track, episode_config_payload, get_track, tracks
from trajslam_bench.envs.episode import EpisodeConfig
from trajslam_bench.planning.safety import SafetyConfig


def test_every_builtin_track_matches_its_pinned_digest():
    assert set(PINNED_DIGESTS) == {t.name for t in tracks() if t.version == TRACK_VERSION}
    changed = {t.name: t.config_digest() for t in tracks() if PINNED_DIGESTS.get(t.name) != t.config_digest()}
    assert not changed, (f"the episode configuration of {sorted(changed)} changed: bump TRACK_VERSION in "
                         f"bench/tracks.py and pin the new digests {changed}")


def test_the_payload_resolves_defaults_profiles_and_the_scenario_version():
    payload = episode_config_payload(EpisodeConfig(scenario="wall-1"))
    assert payload["scenario"]["scenario"] == "wall-1" and isinstance(payload["scenario"]["version"], int)
    assert payload["n_trajectories"] == EpisodeConfig().n_trajectories
    assert payload["filter_noise"]["name"] == "calibrated-invariant" and "q" in payload["filter_noise"]
    assert payload["filter_noise"]["linearization"] == "invariant" and payload["association"] == "exclusive"
    assert set(payload["mjcf"]) == {"robot.xml", "arena_base.xml"}


@pytest.mark.parametrize("change", [
    {"n_trajectories": 11},
    {"safety": SafetyConfig(clearance=0.11)},
    {"filter_noise": "thesis"},
    {"known_correspondence": True},
    {"association": "nn"},
    {"filter_noise": "calibrated"},
])
def test_any_setting_of_the_episode_changes_the_digest(change):
    track = get_track("wall-1-low")
    other = replace(track, config={**track.config, **change})
    assert other.config_digest() != track.config_digest()


def test_wording_version_and_protocol_size_keep_the_digest_but_the_partner_does_not():
    track = get_track("landmarks-15-high")
    assert replace(track, name="x", description="y", version=99).config_digest() == track.config_digest()
    assert track.shortened(1).config_digest() == replace(track, seeds=(1, 2)).config_digest() == track.config_digest()
    assert replace(track, partner="random").config_digest() != track.config_digest()
    assert isinstance(track, Track) and track.as_dict()["config_digest"] == track.config_digest()
