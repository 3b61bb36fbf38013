"""Scoring: the protocol runner, tracks, the harness and its store, statistics, the leaderboard.

>>> from trajslam_bench.bench import run_episode, get_track, run_leaderboard
>>> record = run_episode(get_track("wall-1-low").episode_config(), "nearest-landmark", "shortest-path", 12)
>>> record.rmse_landmarks, record.coverage

``trajslam-bench leaderboard`` scores through :func:`run_leaderboard`; ``pytest --benchmark``
(the plugin in :mod:`trajslam_bench.bench.pytest_plugin`) scores each (track, agent) with
:func:`evaluate` on one :class:`WorkerPool` for the session, and writes the same pages with
:func:`write_leaderboard`.
"""

from trajslam_bench.bench.harness import EpisodeTask, WorkerPool, evaluate, plan
from trajslam_bench.bench.leaderboard import run_leaderboard, write_leaderboard
from trajslam_bench.bench.records import EpisodeRecord, RunManifest
from trajslam_bench.bench.runner import FIXED, run_episode, run_protocol
from trajslam_bench.bench.store import ResultStore
from trajslam_bench.bench.tracks import TEST_SEEDS, Track, get_track, register_track, track_names, tracks

__all__ = ["run_episode", "run_protocol", "FIXED", "EpisodeRecord", "RunManifest", "Track", "TEST_SEEDS", "get_track",
           "register_track", "track_names", "tracks", "EpisodeTask", "plan", "evaluate", "WorkerPool", "ResultStore",
           "run_leaderboard", "write_leaderboard"]
