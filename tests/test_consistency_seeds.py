"""The consistency measurement: out-of-sample seeds and an interval that respects correlated ticks."""

from __future__ import annotations

import numpy as np

from trajslam_bench.cli import build_parser
from trajslam_bench.estimation import chi2_interval, episode_interval
from trajslam_bench.seeding import CALIBRATION_SEEDS, CONSISTENCY_SEEDS, TEST_SEEDS


def test_consistency_seeds_are_out_of_sample_and_the_default():
    assert len(CONSISTENCY_SEEDS) >= 20 and len(set(CONSISTENCY_SEEDS)) == len(CONSISTENCY_SEEDS)
    assert not set(CONSISTENCY_SEEDS) & set(TEST_SEEDS)
    assert not set(CONSISTENCY_SEEDS) & set(CALIBRATION_SEEDS)
    assert not set(CALIBRATION_SEEDS) & set(TEST_SEEDS)
    args = build_parser().parse_args(["consistency"])
    assert list(args.seeds) == list(CONSISTENCY_SEEDS)


def _correlated_chi2(rng, n_episodes, ticks, rho, dof=3):
    """Per episode: chi2(dof) samples whose Gaussian parts follow an AR(1) with coefficient rho."""
    out = []
    for _ in range(n_episodes):
        g = np.empty((ticks, dof))
        g[0] = rng.standard_normal(dof)
        for t in range(1, ticks):
            g[t] = rho * g[t - 1] + np.sqrt(1 - rho ** 2) * rng.standard_normal(dof)
        out.append((g ** 2).sum(axis=1))
    return out


def test_episode_interval_covers_the_mean_where_the_iid_bounds_do_not():
    rng = np.random.default_rng(3)
    episodes = _correlated_chi2(rng, 20, 250, rho=0.98)
    low, high = episode_interval(episodes)
    pooled = float(np.concatenate(episodes).mean())
    assert low < pooled < high
    # the independent-sample bounds around the true mean of 3 are several times narrower
    iid_low, iid_high = chi2_interval(3, sum(len(e) for e in episodes))
    assert (high - low) > 3 * (iid_high - iid_low)
    # and more episodes pin the mean down: a narrower interval
    more = episode_interval(episodes + _correlated_chi2(rng, 60, 250, rho=0.98))
    assert more[1] - more[0] < high - low


def test_episode_interval_coverage_over_repeats():
    # 95 % intervals of 20 correlated episodes contain the true mean 3 in most repeats
    rng = np.random.default_rng(11)
    hits = 0
    for _ in range(40):
        low, high = episode_interval(_correlated_chi2(rng, 20, 100, rho=0.95), n_resamples=999)
        hits += low <= 3.0 <= high
    assert hits >= 32


def test_episode_interval_needs_two_episodes_and_ignores_nan():
    assert np.isnan(episode_interval([np.array([1.0, 2.0])])).all()
    assert np.isnan(episode_interval([np.array([1.0]), np.array([np.nan])])).all()
    low, high = episode_interval([np.array([1.0, np.nan, 3.0]), np.array([2.0, 2.0])], n_resamples=999)
    assert 1.0 <= low <= 2.0 <= high <= 3.0


def test_seed_ranges_on_the_command_line():
    import argparse

    import pytest

    from trajslam_bench.cli.options import _seeds

    assert _seeds("200-203,7") == [200, 201, 202, 203, 7]
    for bad in ("5-3", "1-x", "-4", "3,1-3"):
        with pytest.raises(argparse.ArgumentTypeError):
            _seeds(bad)


def test_a_profile_carries_its_linearization_into_the_episode_filter():
    import pytest

    from trajslam_bench.envs.episode import Episode, EpisodeConfig
    from trajslam_bench.estimation import EKFSLAM
    from trajslam_bench.noise import CALIBRATED, CALIBRATED_FEJ, NoiseProfile, get_profile

    assert get_profile(CALIBRATED).linearization == "standard"
    assert EKFSLAM(noise=CALIBRATED_FEJ).linearization == "fej"
    assert EKFSLAM(noise=CALIBRATED_FEJ, linearization="standard").linearization == "standard"
    assert EKFSLAM(Q=[0.01, 0.001], R=[0.002, 0.0002]).linearization == "standard"
    with pytest.raises(ValueError, match="linearization"):
        NoiseProfile("bad", (0, 0), (0, 0), (0, 0), (0, 0), (0, 0, 0), linearization="iterated")
    episode = Episode(EpisodeConfig(scenario="wall-1", filter_noise=CALIBRATED_FEJ, n_trajectories=1))
    episode.reset(seed=5)
    assert episode.ekf.linearization == "fej" and episode.ekf.motion == "arc"


def test_the_linearization_enters_a_track_digest_only_when_it_is_not_the_default():
    from dataclasses import replace

    from trajslam_bench.bench.tracks import Track, tracks
    from trajslam_bench.noise import CALIBRATED_FEJ

    track = next(t for t in tracks() if t.name == "wall-1-low")
    fej = replace(track, config={**dict(track.config), "filter_noise": CALIBRATED_FEJ})
    assert isinstance(fej, Track) and fej.config_digest() != track.config_digest()
