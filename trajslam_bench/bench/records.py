"""What a scoring run writes down: one typed record per episode and one manifest per run.

Records are plain data, written as strict JSON (RFC 8259: no ``NaN``). A metric that is
undefined for an episode is ``null``: an RMSE of an episode with no completed tick (it
ended at its first decision), or a landmark RMSE before any landmark was observed.

Metrics (the thesis's definitions, :mod:`trajslam_bench.metrics`):

* ``rmse_position`` (m): per tick ``sqrt(((x - x^)^2 + (y - y^)^2) / 2)``;
  ``rmse_orientation`` (rad): per tick ``|wrap(theta - theta^)|``; ``rmse_landmarks`` (m):
  per tick ``sqrt(sum_j |l_j - l^_j|^2 / n)`` over the ``n`` landmarks in the map, each
  matched to the true landmark its first observation came from. Each is averaged over
  the ticks of a trajectory, then over the episode's trajectories.
* ``coverage`` (%): share of the arena's landmarks observed at least once.
* ``collision_free``: trajectories without a collision; ``collided``: the episode ended on
  one (the robot's chassis touched a wall: MuJoCo contacts).
* ``explored_share``, ``explored_area_m2``, ``map_accuracy``: the occupancy grid against
  the arena's ground truth.

Exploration efficiency (:mod:`trajslam_bench.envs.progress`; records written before these
fields existed lack them, and load with their defaults: NaN, ``None``, empty):

* ``distance_m`` (m): the true path length of the robot's base, summed over control ticks
  from the simulator's base position.
* ``ticks_to_50``, ``ticks_to_90``: the first tick at which at least 50 % (90 %) of the
  arena's landmarks had been observed; ``distance_to_50_m``, ``distance_to_90_m``: the
  distance travelled by then. ``null`` when the episode never got there.
* ``discoveries``: columns ``tick``, ``distance_m``, ``landmarks``, one entry for tick 0
  and one per tick at which the count of observed landmarks rose: the coverage against
  ticks and against distance, exact to the tick (a step function; after the episode's last
  tick it stays at its final value).
* ``progress``: columns ``tick``, ``distance_m``, ``coverage`` (%), ``explored_share`` and
  ``rmse_landmarks`` (m, the trajectory's own, ``null`` at tick 0), one entry for tick 0
  and one at the end of each trajectory: the explored share and the landmark RMSE along
  the episode. Its last entry holds the episode's final coverage and explored share.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any
from collections.abc import Iterable, Mapping, Sequence

# strict_json and git_commit live in trajslam_bench.io; they stay importable from here
from trajslam_bench.io import git_commit, strict_json
from trajslam_bench.metrics import average_metrics, collision_free_trajectories

__all__ = ["EpisodeRecord", "RunManifest", "episode_metrics", "efficiency_metrics", "strict_json", "git_commit",
           "TIDY_COLUMNS", "tidy_row", "trajectory_rows", "columns"]

_NAN = float("nan")


def episode_metrics(episode) -> dict:
    """Episode-level metrics of a finished :class:`~trajslam_bench.envs.episode.Episode`."""
    per = [t.as_dict() for t in episode.trajectories]
    avg = average_metrics([{k: t[k] for k in ("rmse_position", "rmse_orientation", "rmse_landmarks")} for t in per]) \
        if per else {"rmse_position": _NAN, "rmse_orientation": _NAN, "rmse_landmarks": _NAN}
    quality = episode.map_quality()
    return {
        **{k: float(v) for k, v in avg.items()},
        "coverage": float(episode.coverage),
        "trajectories": len(per),
        "collision_free": collision_free_trajectories([t["collided"] for t in per]),
        "collided": bool(episode.collided),
        "aborted": episode.aborted,
        "ticks": int(episode.tick),
        "landmarks": int(len(episode.arena.landmarks)),
        "landmarks_in_state": int(episode.ekf.n_landmarks),
        "map_accuracy": float(quality["accuracy"]),
        "explored_area_m2": float(quality["explored_area_m2"]),
        "explored_share": float(quality["explored_share"]),
        "sum_trace_P": float(sum(t["sum_trace_P"] for t in per)),
        **efficiency_metrics(episode),
    }


def efficiency_metrics(episode) -> dict:
    """The efficiency fields of a finished episode (see the module docstring)."""
    progress = episode.progress
    out: dict[str, Any] = {"distance_m": float(progress.distance)}
    for percent in (50, 90):
        tick, distance = progress.first_reaching(percent)
        out[f"ticks_to_{percent}"] = tick
        out[f"distance_to_{percent}_m"] = distance
    out["discoveries"] = progress.discoveries()
    out["progress"] = progress.samples()
    return out


@dataclass
class EpisodeRecord:
    """One scored episode.

    Identity: ``track``, ``high``, ``low``, ``seed`` (protocol seed) and ``episode`` (its
    index ``k``); ``episode_seed`` is the world seed they define. ``status`` is ``"ok"`` or
    ``"failed"`` (the agent raised, or returned NaN or a wrongly shaped action; ``error``
    says what, and the metrics are ``None``). The metric fields, the efficiency ones
    included, are described in the module docstring; ``per_trajectory`` holds each
    trajectory's own metrics. :attr:`has_efficiency` tells a record written before the
    efficiency fields existed.
    """

    track: str | None
    scenario: str
    high: str
    low: str
    seed: int
    episode: int
    episode_seed: int
    rmse_position: float = _NAN
    rmse_orientation: float = _NAN
    rmse_landmarks: float = _NAN
    coverage: float = _NAN
    trajectories: int = 0
    collision_free: int = 0
    collided: bool = False
    aborted: str | None = None
    ticks: int = 0
    landmarks: int = 0
    landmarks_in_state: int = 0
    map_accuracy: float = _NAN
    explored_area_m2: float = _NAN
    explored_share: float = _NAN
    sum_trace_P: float = _NAN
    distance_m: float = _NAN
    ticks_to_50: int | None = None
    ticks_to_90: int | None = None
    distance_to_50_m: float | None = None
    distance_to_90_m: float | None = None
    per_trajectory: list = field(default_factory=list)
    discoveries: dict = field(default_factory=dict)
    progress: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    timings_s: dict = field(default_factory=dict)
    status: str = "ok"
    error: str | None = None

    def __getitem__(self, key: str):  # records read like the dictionaries they replace
        if not isinstance(key, str) or key not in self.__dataclass_fields__:
            raise KeyError(key)
        return getattr(self, key)

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and key in self.__dataclass_fields__

    @property
    def has_efficiency(self) -> bool:
        """The record carries the efficiency fields (a finished episode scored by this version)."""
        return self.status == "ok" and bool(self.discoveries)

    @property
    def key(self) -> tuple:
        """The episode's identity (without agent versions)."""
        return (self.track, self.high, self.low, self.seed, self.episode)

    def as_dict(self) -> dict:
        """Strict-JSON dictionary (non-finite metrics become ``None``)."""
        # strict_json builds new containers all the way down, so dataclasses.asdict's deep
        # copy before it would only double the work (most of writing a full leaderboard's JSON)
        return strict_json({f.name: getattr(self, f.name) for f in fields(self)})

    @classmethod
    def from_dict(cls, data: dict) -> EpisodeRecord:
        """The inverse of :meth:`as_dict` (``None`` metrics come back as NaN)."""
        names = {f.name: f for f in fields(cls)}
        kwargs = {}
        for k, v in data.items():
            if k not in names:
                continue
            if v is None and names[k].default is _NAN:
                v = _NAN
            kwargs[k] = v
        return cls(**kwargs)


TIDY_COLUMNS = ("agent", "partner", "level")
"""The columns that name an episode's agent under test whatever its level: ``agent`` (the
agent of ``level``), ``partner`` (the agent at the other level) and ``level``."""

_NESTED = ("per_trajectory", "timings_s", "discoveries", "progress")


def tidy_row(record: Mapping[str, Any], level: str) -> dict[str, Any]:
    """One flat row of an episode record: ``agent``, ``partner``, ``level``, then its scalar fields.

    ``level`` is the level under test (a track's level). ``high`` and ``low`` stay as they
    are; the nested ``per_trajectory``, ``timings_s``, ``discoveries`` and ``progress`` are
    left out (see :func:`trajectory_rows`).
    """
    if level not in ("high", "low"):
        raise ValueError(f"level must be 'high' or 'low', got {level!r}")
    partner = "low" if level == "high" else "high"
    flat = {k: v for k, v in record.items() if k not in _NESTED}
    return {"agent": record[level], "partner": record[partner], "level": level, **flat}


def trajectory_rows(record: Mapping[str, Any], level: str) -> list[dict[str, Any]]:
    """The trajectories of an episode record, one flat row each.

    Each row has the episode's identity (``agent``, ``partner``, ``level``, ``track``,
    ``scenario``, ``seed``, ``episode``, ``episode_seed``), ``trajectory`` (its index) and the
    trajectory's metrics; the predicted collision becomes ``predicted_collides``,
    ``predicted_index``, ``predicted_x``, ``predicted_y``, ``predicted_cause`` and
    ``predicted_clearance`` (``None`` where the sweep had no contact or did not run).
    """
    ident = {k: v for k, v in tidy_row(record, level).items()
             if k in (*TIDY_COLUMNS, "track", "scenario", "seed", "episode", "episode_seed")}
    rows = []
    for t in record.get("per_trajectory") or []:
        flat = {k: v for k, v in t.items() if k not in ("index", "predicted_collision")}
        p = t.get("predicted_collision") or {}
        point = p.get("point") or [None, None]
        rows.append({**ident, "trajectory": t.get("index"), **flat, "predicted_collides": p.get("collides"),
                     "predicted_index": p.get("index"), "predicted_x": point[0], "predicted_y": point[1],
                     "predicted_cause": p.get("cause"), "predicted_clearance": p.get("clearance")})
    return rows


def columns(rows: Sequence[Mapping[str, Any]], order: Iterable[str] = ()) -> dict[str, list]:
    """Rows as ``{column: [value per row]}`` (pandas' ``orient="list"``), ``order``'s columns first."""
    names = list(dict.fromkeys([*order, *(k for r in rows for k in r)]))
    return {k: [r.get(k) for r in rows] for k in names}


@dataclass
class RunManifest:
    """What a scoring run was: enough to reproduce it and to check a trained agent against it.

    Attributes:
        tracks: the tracks' definitions (name, version, scenario, level, partner, seeds,
            episodes, metric).
        agents: each agent's metadata (name, level, version or weights' hash, source,
            privileged, learned).
        episode_config: the full episode configuration of each track.
        observation_fingerprint: per level, the hash of the observation and action spaces
            the agents were scored with.
        package_version, git_commit: the code that scored.
        created: ISO timestamp.
        environment: the software stack and CPU that scored
            (:func:`trajslam_bench.fingerprint.environment_fingerprint`).
    """

    tracks: list
    agents: list
    episode_config: dict
    observation_fingerprint: dict
    package_version: str
    git_commit: str | None
    created: str
    environment: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return strict_json(asdict(self))
