"""Named, versioned benchmark tracks: a scenario, the level scored, its partner and its metric.

A track fixes everything but the agent under test: the scenario, which level the agent
plays, the agent at the other level (the *partner*), the metric that ranks (with the ones
reported beside it), the protocol (test seeds 12, 1111, 98, 4321, 123 x 20 episodes) and
any episode settings. Bump a track's ``version`` whenever anything that changes its
numbers changes; results are stored under it.

A track's :meth:`Track.config_digest` hashes its complete episode configuration: every
:class:`~trajslam_bench.envs.episode.EpisodeConfig` field with the defaults resolved, the
scenario's version and the values of both noise profiles. The built-in tracks pin their
digests (``PINNED_DIGESTS``), so a changed default fails the test suite until the track
version is bumped; leaderboard manifests record the digest and ``trajslam-bench verify``
compares it.

The first four are the thesis's experiments (Tables 5.4 to 5.7): low-level RMSE among 30
landmarks and with one wall, each behind the thesis's nearest-unobserved-landmark
heuristic; coverage among 15 landmarks and with one wall, each above the straight line.
The others are harder arenas for both levels; their low-level tracks sit behind frontier
exploration, which uses no ground truth and does not get stuck behind walls.

Any arena file (an MJCF arena, a ROS map YAML, a room polygon JSON) is a track too, named
``PATH:LEVEL`` wherever a track name goes (:func:`arena_track`): the built-in tracks' partners,
metrics and protocol on that arena, so a user's own map is scored as the built-in arenas are.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any
from collections.abc import Mapping, Sequence

from trajslam_bench.contract import DEFAULT_PARTNER, Level
from trajslam_bench.envs.episode import EpisodeConfig
from trajslam_bench.noise import get_profile
from trajslam_bench.seeding import TEST_SEEDS
from trajslam_bench.world.mjcf_builder import MJCF_DIR
from trajslam_bench.world.scenarios import Scenario, get_scenario, is_registered

__all__ = ["Track", "TEST_SEEDS", "get_track", "arena_track", "track_names", "register_track", "tracks",
           "episode_config_payload", "PINNED_DIGESTS", "one_off_track"]

_LOW_METRICS = ("rmse_landmarks", "rmse_position", "rmse_orientation")
_HIGH_METRICS = ("coverage", "explored_share", "rmse_landmarks")


@dataclass(frozen=True)
class Track:
    """One benchmark track.

    Attributes:
        name: how it is selected (``--bench-tracks``, ``trajslam-bench leaderboard --tracks``).
        version: bumped whenever its numbers would change.
        scenario: the registered scenario it runs (a :class:`Scenario` itself on a one-off
            track, such as ``trajslam-bench run`` builds for an arena file).
        level: the level the agent under test plays (``"low"`` or ``"high"``).
        partner: the agent at the other level.
        metric: the metric that ranks (the first of ``metrics``).
        metrics: every metric reported.
        higher_is_better: direction of ``metric``.
        seeds, episodes: the protocol (episodes per seed).
        config: further :class:`~trajslam_bench.envs.episode.EpisodeConfig` fields.
        description: one line; ``thesis``: the thesis table it reproduces (or ``""``).
        source: the ``PATH:LEVEL`` an arena file's track was made from (:func:`arena_track`),
            ``""`` for a registered track: kept with the results, so ``verify`` can rebuild it.
    """

    name: str
    version: int
    scenario: str | Scenario
    level: Level
    partner: str
    metrics: tuple[str, ...]
    higher_is_better: bool
    seeds: tuple[int, ...] = TEST_SEEDS
    episodes: int = 20
    config: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""
    thesis: str = ""
    source: str = ""

    @property
    def metric(self) -> str:
        return self.metrics[0]

    @property
    def scenario_name(self) -> str:
        """The scenario's name: :attr:`scenario` itself, or the name of a :class:`Scenario`."""
        return self.scenario if isinstance(self.scenario, str) else self.scenario.name

    @property
    def partner_level(self) -> Level:
        return "high" if self.level == "low" else "low"

    def episode_config(self) -> EpisodeConfig:
        """The episode settings of every episode of the track."""
        return EpisodeConfig(scenario=self.scenario, **dict(self.config))

    def pair(self, agent: str) -> tuple[str, str]:
        """``(high, low)`` agent names with ``agent`` at the track's level."""
        return (agent, self.partner) if self.level == "high" else (self.partner, agent)

    def shortened(self, episodes: int) -> Track:
        """The same track with ``episodes`` per seed (smoke runs)."""
        return replace(self, episodes=int(episodes))

    def on_seeds(self, seeds: Sequence[int]) -> Track:
        """The same track on other protocol seeds (held-out checks: anything but the test seeds).

        Raises:
            ValueError: no seed, a repeated one or a negative one.
        """
        chosen = tuple(int(s) for s in seeds)
        if not chosen or len(set(chosen)) != len(chosen) or min(chosen) < 0:
            raise ValueError(f"need distinct seeds >= 0, got {list(seeds)}")
        return replace(self, seeds=chosen)

    def config_digest(self) -> str:
        """16 hex digits of sha256 over everything that fixes the track's episodes.

        The resolved episode configuration (:func:`episode_config_payload`), the level and
        the partner: what decides each episode's numbers. Not the name, version or wording,
        nor the seeds and episodes per seed, which choose episodes without changing any (a
        shortened smoke run keeps the digest).
        """
        payload = {"episode": episode_config_payload(self.episode_config()), "level": self.level,
                   "partner": self.partner}
        text = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def as_dict(self) -> dict:
        return {"name": self.name, "version": self.version, "scenario": self.scenario_name, "level": self.level,
                "partner": self.partner, "metric": self.metric, "metrics": list(self.metrics),
                "higher_is_better": self.higher_is_better, "seeds": list(self.seeds), "episodes": self.episodes,
                "config": dict(self.config), "config_digest": self.config_digest(),
                "description": self.description, "thesis": self.thesis, "source": self.source}


def _plain(value: Any) -> Any:
    # JSON-ready and deterministic: dataclasses by field, numbers as Python floats
    if isinstance(value, Scenario):
        return {"scenario": value.name, "version": value.version}
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return _plain(value.tolist())
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return repr(value)  # exact, and NaN/inf stay representable
    raise TypeError(f"cannot fingerprint a {type(value).__name__} in a track's configuration")


#: What a noise profile decides, read by name: how the profile class stores them does not matter.
_PROFILE_VALUES = ("sim_q", "sim_r", "q", "r", "cx", "q_cov", "slip", "dt", "motion", "linearization",
                   "odometry_scale")


def _profile_values(profile: Any) -> dict:
    return {"name": profile.name, **{k: _plain(getattr(profile, k)) for k in _PROFILE_VALUES}}


def episode_config_payload(config: EpisodeConfig) -> dict:
    """Every field of ``config`` as plain data, the scenario and noise profiles resolved.

    The scenario appears as its name and version; ``noise`` and ``filter_noise`` as the
    profiles' values, so editing a profile changes the payload as much as renaming it.
    """
    payload = _plain(config)
    scenario = config.scenario if isinstance(config.scenario, Scenario) else get_scenario(config.scenario)
    payload["scenario"] = {"scenario": scenario.name, "version": scenario.version}
    if not is_registered(scenario):  # an arena file, whose edits no version number follows
        payload["scenario"]["layout"] = scenario.layout_digest
    payload["noise"] = _profile_values(get_profile(config.noise))
    payload["filter_noise"] = _profile_values(get_profile(config.filter_noise or config.noise))
    # the robot and the arena template are files the episodes compile; \r dropped so that a
    # checkout with Windows line endings hashes the same
    payload["mjcf"] = {name: hashlib.sha256((MJCF_DIR / name).read_bytes().replace(b"\r", b"")).hexdigest()
                       for name in ("robot.xml", "arena_base.xml")}
    return payload


#: Version of the built-in tracks. 2: the filter corrects the base's odometry (it over-reads its
#: turn rate by 2.2 %), which changes every RMSE and, through the estimate, every trajectory.
#: 3: the invariant EKF (``calibrated-invariant``) with exclusive association per tick, the
#: filter whose pose NEES is closest to its chi-square expectation (README, "Consistency").
TRACK_VERSION = 3


def _low(scenario: str, partner: str, description: str, thesis: str = "") -> Track:
    return Track(f"{scenario}-low", TRACK_VERSION, scenario, "low", partner, _LOW_METRICS, False,
                 description=description, thesis=thesis)


def _high(scenario: str, description: str, thesis: str = "") -> Track:
    return Track(f"{scenario}-high", TRACK_VERSION, scenario, "high", DEFAULT_PARTNER["high"], _HIGH_METRICS, True,
                 description=description, thesis=thesis)


def one_off_track(scenario: str | Scenario, level: Level, partner: str, *, seeds: Sequence[int], episodes: int,
                  config: Mapping[str, Any] | None = None) -> Track:
    """A track that is not registered: one pair on one scenario, as ``trajslam-bench run`` scores it.

    Named ``run-SCENARIO``, version 0 (nothing is stored under it), with the metrics and
    direction of the built-in tracks of its level.
    """
    name = scenario if isinstance(scenario, str) else scenario.name
    metrics, higher = (_HIGH_METRICS, True) if level == "high" else (_LOW_METRICS, False)
    return Track(f"run-{name}", 0, scenario, level, partner, metrics, higher, seeds=tuple(int(s) for s in seeds),
                 episodes=int(episodes), config=dict(config or {}))


_TRACKS: dict[str, Track] = {}


def register_track(track: Track, *, overwrite: bool = False) -> Track:
    """Add a track (raises ``ValueError`` on a taken name unless ``overwrite``)."""
    if track.name in _TRACKS and not overwrite:
        raise ValueError(f"a track named {track.name!r} already exists")
    if track.level not in ("high", "low"):
        raise ValueError(f"track {track.name!r}: level must be 'high' or 'low', got {track.level!r}")
    _TRACKS[track.name] = track
    return track


for _t in (
    _low("landmarks-30", "nearest-landmark", "trajectory RMSE among 30 random landmarks", "Table 5.4"),
    _high("landmarks-15", "landmark coverage among 15 random landmarks", "Table 5.5"),
    _low("wall-1", "nearest-landmark", "trajectory RMSE with one random wall", "Table 5.6"),
    _high("wall-1", "landmark coverage with one random wall", "Table 5.7"),
    _low("walls-5", "frontier", "trajectory RMSE among 5 random walls"),
    _high("walls-5", "landmark coverage among 5 random walls"),
    _low("walls-15", "frontier", "trajectory RMSE among 15 random walls"),
    _high("walls-15", "landmark coverage among 15 random walls"),
    _low("maze", "frontier", "trajectory RMSE in the hand-authored maze"),
    _high("maze", "landmark coverage in the hand-authored maze"),
):
    register_track(_t)


#: The built-in tracks' :meth:`Track.config_digest` at ``TRACK_VERSION``. A test compares them:
#: when a default the episodes use changes, bump ``TRACK_VERSION`` and write the new digests.
PINNED_DIGESTS: dict[str, str] = {
    "landmarks-30-low": "1e1a52c70665d6e6",
    "landmarks-15-high": "5349ac16ee4fff65",
    "wall-1-low": "6ce60c9df2a5d00d",
    "wall-1-high": "8cef7c573224cf9e",
    "walls-5-low": "4b4b898f42cdeb63",
    "walls-5-high": "82f7cea749b01298",
    "walls-15-low": "fc49df67f472e205",
    "walls-15-high": "9838cfc971d3a00f",
    "maze-low": "6056a3167ade093e",
    "maze-high": "1334ba4738b74512",
}


def track_names() -> list[str]:
    """Registered track names, thesis tracks first."""
    return list(_TRACKS)


def tracks() -> list[Track]:
    """Every registered track."""
    return list(_TRACKS.values())


def _arena_suffixes() -> tuple[str, ...]:
    from trajslam_bench.world.polygon_map import POLYGON_SUFFIXES
    from trajslam_bench.world.ros_map import MAP_SUFFIXES
    from trajslam_bench.world.user_arena import MJCF_SUFFIXES

    return MJCF_SUFFIXES + MAP_SUFFIXES + POLYGON_SUFFIXES


def _arena_spec(name: str) -> tuple[str, Level] | None:
    path, sep, level = name.rpartition(":")
    if sep and level in ("high", "low") and Path(path).suffix.lower() in _arena_suffixes():
        return path, level  # type: ignore[return-value]
    return None


def arena_track(spec: str) -> Track:
    """The track of an arena file at one level: ``spec`` is ``"PATH:LEVEL"``.

    ``PATH`` is anything :func:`~trajslam_bench.world.scenarios.get_scenario` reads as a
    file (an MJCF arena, a ROS map YAML with its ``scale:``, a room polygon JSON) and
    ``LEVEL`` ``high`` or ``low``. The track is what the built-in tracks of that level are
    on their arenas: partner ``shortest-path`` under a high-level agent and ``frontier``
    above a low-level one, the same metrics, the five test seeds x 20 episodes, the same
    ``TRACK_VERSION`` (it takes the same episode defaults). It is named ``<file
    stem>-<level>`` and keeps ``spec`` as its :attr:`Track.source`. Its digest covers the
    arena's layout, so ``verify`` reports an edited file; its records are keyed by the name
    and version, so score an edited map into a new folder or with ``--fresh``.

    Raises:
        KeyError: ``spec`` is not ``PATH:LEVEL`` with a known file ending, or its name is a
            registered track's.
        ArenaError: the file cannot be read as an arena (the message names it).
    """
    parsed = _arena_spec(spec)
    if parsed is None:
        raise KeyError(f"{spec!r} is not an arena track: PATH:high or PATH:low, PATH ending in "
                       f"{' / '.join(_arena_suffixes())}")
    path, level = parsed
    scenario = get_scenario(path)
    name = f"{scenario.name}-{level}"
    if name in _TRACKS:
        raise KeyError(f"{spec!r}: its track name {name!r} is a registered track's; rename the file")
    if level == "high":
        return Track(name, TRACK_VERSION, scenario, "high", DEFAULT_PARTNER["high"], _HIGH_METRICS, True,
                     description=f"landmark coverage on the arena of {path}", source=spec)
    return Track(name, TRACK_VERSION, scenario, "low", "frontier", _LOW_METRICS, False,
                 description=f"trajectory RMSE on the arena of {path}", source=spec)


def get_track(name: str | Track) -> Track:
    """A track by name, or an arena file's track named ``PATH:LEVEL`` (:func:`arena_track`);
    a :class:`Track` passes through.

    Raises:
        KeyError: unknown name (the message lists the known ones).
        ArenaError: ``PATH:LEVEL`` names a file that is not a valid arena.
    """
    if isinstance(name, Track):
        return name
    if name not in _TRACKS and _arena_spec(name) is not None:
        return arena_track(name)
    try:
        return _TRACKS[name]
    except KeyError:
        raise KeyError(f"unknown track {name!r}; known: {', '.join(_TRACKS)} (or an arena file's PATH:high, "
                       f"PATH:low)") from None
