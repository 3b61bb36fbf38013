"""Running the filter (and, with scans, the mapper) on a recorded log.

:func:`run_log` feeds a :class:`~trajslam_bench.logs.RobotLog` to an
:class:`~trajslam_bench.estimation.EKFSLAM` through a
:class:`~trajslam_bench.estimation.StampedFilter`, stamp by stamp in time order; at one stamp
the odometry comes first, then the measurements, then the scan, then the truth. Each scan is
drawn into an occupancy grid from the pose estimated at its stamp (the mapper never feeds
back into the filter, so the grid is drawn once the run is done, on a grid covering the
path). Where the log has ground truth it scores the run:

over the truth rows at or after the first odometry (a truth stamp between the filter's stamps
is compared with the estimate predicted to it, without changing the filter), with ``dx, dy,
dtheta`` the error of a row:

* ``position_rmse``: the root mean square position error ``sqrt(mean(dx^2 + dy^2))``;
* ``position_error_thesis``: the thesis's pose metric, the mean over rows of
  ``sqrt((dx^2 + dy^2) / 2)`` (:func:`trajslam_bench.metrics.position_errors`; a mean of
  per-row errors, not an RMSE: about ``position_rmse / sqrt(2)`` when the error is steady);
* ``orientation_rmse`` ``sqrt(mean(dtheta^2))`` and ``orientation_error_mean``
  ``mean(|dtheta|)``;
* ``rmse_position`` and ``rmse_orientation``: the same numbers as
  ``position_error_thesis`` and ``orientation_error_mean``, under the names earlier
  versions wrote;
* ``rmse_landmarks``: ``sqrt(mean ||l - l_true||^2)`` over the mapped landmarks, each
  matched to the true landmark of its id (``slot_ids``) or, when the measurements carry no
  ids, by the one-to-one assignment of least total distance (landmarks farther than
  ``match_radius`` from their partner stay unmatched); ``matched`` of ``true_landmarks``;
* ``nees``: mean pose NEES over the truth rows that fall on a filter stamp.

The trace (:meth:`LogRun.save_trace`) keeps the truth: the true pose interpolated at every
filter stamp the truth covers, and the true position of every matched landmark.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from trajslam_bench.estimation import EKFSLAM, EstimationError, StampedFilter, TraceRecorder, nees
from trajslam_bench.estimation.models import motion_model
from trajslam_bench.geometry import GridSpec
from trajslam_bench.mapping import OccupancyGridMapper
from trajslam_bench.metrics import orientation_errors, position_errors

from .format import LogError, RobotLog

__all__ = ["LogRun", "run_log"]

# processing order of events sharing a stamp
_ODOMETRY, _MEASUREMENTS, _SCAN, _TRUTH = range(4)


@dataclass
class LogRun:
    """The outcome of :func:`run_log`.

    Attributes:
        log: the log that was run.
        ekf: the filter after the last stamp (``ekf.pose``, ``ekf.landmarks``,
            ``ekf.covariance``, ``ekf.slot_ids``).
        recorder: the trace of every filter tick (``recorder.to_arrays()``, ``.save(path)``);
            ``replay`` of it reproduces the run exactly.
        times: stamp of every filter tick (``(T,)``).
        poses: estimated pose after every filter tick (``(T, 3)``).
        mapper: the occupancy grid mapper (``None`` without scans).
        truth_times, truth_poses, estimated_at_truth: the truth rows that were scored and
            the estimates compared with them.
        metrics: ``position_rmse``, ``position_error_thesis``, ``orientation_rmse``,
            ``orientation_error_mean`` (and their former names ``rmse_position``,
            ``rmse_orientation``), ``rmse_landmarks``, ``nees``, ``landmarks``,
            ``matched``, ``true_landmarks``, ``match_radius`` (``None`` when matched by
            id), ``ticks``, ``measurements``, ``scans`` (NaN where the log has no truth
            for it).
        matches: index into ``log.landmarks`` of the true landmark of each slot (-1: none).
    """

    log: RobotLog
    ekf: EKFSLAM
    recorder: TraceRecorder
    times: np.ndarray
    poses: np.ndarray
    mapper: OccupancyGridMapper | None
    truth_times: np.ndarray
    truth_poses: np.ndarray
    estimated_at_truth: np.ndarray
    metrics: dict = field(default_factory=dict)
    matches: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))

    def as_dict(self) -> dict:
        """Strict-JSON summary: metrics, final pose, landmarks, their slot ids, pose covariance."""
        from trajslam_bench.io import strict_json

        return strict_json({"metrics": self.metrics, "pose": self.ekf.pose, "landmarks": self.ekf.landmarks,
                            "slot_ids": list(self.ekf.slot_ids), "pose_covariance": self.ekf.pose_covariance})

    def summary(self) -> str:
        """A few lines for a terminal."""
        m = self.metrics
        t = self.times
        lines = [f"{self.log.source}: {m['ticks']} filter ticks over {t[-1] - t[0] if len(t) else 0.0:.2f} s, "
                 f"{m['measurements']} measurements, {m['scans']} scans, {m['landmarks']} landmarks mapped",
                 f"final pose ({', '.join(f'{v:.4f}' for v in self.ekf.pose)})"]
        if np.isfinite(m["position_rmse"]):
            lines.append(f"against {len(self.truth_times)} truth rows: position RMSE {m['position_rmse']:.4f} m "
                         f"(sqrt of the mean of dx^2 + dy^2), thesis position error {m['position_error_thesis']:.4f} m "
                         f"(mean of sqrt((dx^2 + dy^2) / 2)); orientation RMSE {m['orientation_rmse']:.4f} rad, "
                         f"mean |dtheta| {m['orientation_error_mean']:.4f} rad; mean NEES {m['nees']:.2f} (expected 3)")
        if m["true_landmarks"]:
            how = "by id" if m["match_radius"] is None else f"within {m['match_radius']:g} m"
            rmse = f"{m['rmse_landmarks']:.4f} m" if np.isfinite(m["rmse_landmarks"]) else "n/a"
            lines.append(f"landmark RMSE {rmse} over {m['matched']} of {m['true_landmarks']} true landmarks "
                         f"matched {how} ({m['landmarks']} mapped)")
        return "\n".join(lines)

    def trace_arrays(self) -> dict[str, np.ndarray]:
        """The filter's trace (:meth:`~trajslam_bench.estimation.TraceRecorder.to_arrays`) with
        ``landmarks_true`` set to the true position of each slot's matched landmark."""
        arrays = self.recorder.to_arrays()
        if self.log.landmarks is not None:
            lm_true = arrays["landmarks_true"]
            for slot, j in enumerate(self.matches.tolist()):
                if j >= 0 and slot < len(lm_true):
                    lm_true[slot] = self.log.landmarks[j, 1:]
        return arrays

    def save_trace(self, path) -> None:
        """Write :meth:`trace_arrays` as a compressed ``.npz`` (:func:`~trajslam_bench.estimation.replay`
        and :func:`~trajslam_bench.estimation.load_trace` read it)."""
        # numpy's stub lets a ``**`` mapping reach ``allow_pickle``: the keys here are array names
        np.savez_compressed(path, **self.trace_arrays())  # type: ignore[arg-type]


def _truth_at(truth: np.ndarray, t: float) -> np.ndarray:
    """Truth pose at ``t``, linear between rows (heading unwrapped)."""
    return _TruthTrack(truth).at(t)


class _TruthTrack:
    """The truth poses, interpolated linearly (heading unwrapped once, for all look-ups)."""

    def __init__(self, truth: np.ndarray) -> None:
        self.t = truth[:, 0]
        self.x, self.y = truth[:, 1], truth[:, 2]
        self.heading = np.unwrap(truth[:, 3])

    def covers(self, t: float) -> bool:
        return len(self.t) > 0 and self.t[0] <= t <= self.t[-1]

    def at(self, t: float) -> np.ndarray:
        pose = np.array([np.interp(t, self.t, self.x), np.interp(t, self.t, self.y),
                         np.interp(t, self.t, self.heading)])
        pose[2] = (pose[2] + np.pi) % (2 * np.pi) - np.pi
        return pose


def run_log(log: RobotLog, *, x0=None, P0=None, max_range: float | None = None, resolution: float = 0.005,
            match_radius: float = 0.5, **filter_options) -> LogRun:
    """Run the filter, and the mapper where the log has scans, on ``log``.

    Args:
        log: a :class:`~trajslam_bench.logs.RobotLog` (:func:`~trajslam_bench.logs.read_log`).
        x0: start pose at the first odometry stamp; default the truth there (interpolated)
            when the log has truth covering it, else ``(0, 0, 0)``.
        P0: start pose covariance ``(3, 3)`` (default zero: the start pose defines the map
            frame).
        max_range: the LIDAR's range (m): rays at or beyond it hit nothing; default the
            longest ray of the log.
        resolution: occupancy grid cell size (m).
        match_radius: farthest distance (m) of an id-less landmark from its true partner
            for it to count in ``rmse_landmarks`` (default 0.5; unused when matched by id).
        **filter_options: :class:`~trajslam_bench.estimation.EKFSLAM` arguments: the noise
            (``noise="calibrated"``, or ``Q=`` / ``Q_density=``, ``R=``, ``Cx=``, ...),
            ``motion=``, ``linearization=``, ``known_correspondence=`` (needs ids), ...

    Raises:
        EstimationError: bad filter options, or the filter failing on the data.
        LogError: ``known_correspondence`` on a log whose measurements have no ids.
    """
    if filter_options.get("known_correspondence") and np.any(log.ids < 0):
        raise LogError(f"{log.source}: known_correspondence needs an id for every measurement")
    if not match_radius > 0:
        raise LogError(f"match_radius must be > 0 (m), got {match_radius!r}")
    t0 = log.start
    truth = log.truth
    track = _TruthTrack(truth) if truth is not None and len(truth) else None
    if x0 is None:
        x0 = track.at(t0) if track is not None and track.covers(t0) else np.zeros(3)
    ekf = EKFSLAM(x0, P0, **filter_options)
    recorder = TraceRecorder(ekf, t0=t0)
    stamped = StampedFilter(ekf, t0=t0, recorder=recorder)

    events: list[tuple[float, int, int]] = [(float(t), _ODOMETRY, i) for i, t in enumerate(log.odometry[:, 0])]
    groups = log.measurement_groups()
    events += [(t, _MEASUREMENTS, i) for i, (t, _, _) in enumerate(groups)]
    scans = log.scan_groups()
    events += [(t, _SCAN, i) for i, (t, _, _) in enumerate(scans)]
    if truth is not None:
        events += [(float(t), _TRUTH, i) for i, t in enumerate(truth[:, 0]) if t >= t0]
    events.sort()

    times, poses, pose_covs = [], [], []
    scan_poses = []
    truth_rows, est_at_truth, truth_cov = [], [], []

    def true_pose(t: float):
        return track.at(t) if track is not None and track.covers(t) else None

    def keep(summary) -> None:
        if summary is not None:
            times.append(stamped.time)
            poses.append(ekf.pose)
            pose_covs.append(ekf.pose_covariance)

    for t, kind, i in events:
        try:
            if kind == _ODOMETRY:
                _, v, w = log.odometry[i]
                keep(stamped.odometry(t, v, w, pose_true=true_pose(t)))
            elif kind == _MEASUREMENTS:
                _, zs, ids = groups[i]
                keep(stamped.measurements(t, zs, ids if log.has_ids else None, pose_true=true_pose(t)))
            elif kind == _SCAN:
                scan_poses.append(_pose_at(ekf, stamped, t))
            else:
                truth_rows.append(i)
                est_at_truth.append(_pose_at(ekf, stamped, t))
                truth_cov.append(ekf.pose_covariance if t == stamped.time else np.full((3, 3), np.nan))
        except EstimationError as exc:
            raise EstimationError(f"{log.source} at t={t!r}: {exc}") from exc

    mapper = None
    if scans:
        mapper = _map(scans, np.array(scan_poses), max_range, resolution, log)
    truth_times = truth[truth_rows, 0] if truth is not None else np.empty(0)
    truth_poses = truth[truth_rows, 1:] if truth is not None else np.empty((0, 3))
    est = np.array(est_at_truth, float).reshape(-1, 3)
    metrics = {"ticks": len(times), "measurements": int(len(log.measurements)), "scans": len(scans),
               "landmarks": ekf.n_landmarks, "position_rmse": float("nan"), "position_error_thesis": float("nan"),
               "orientation_rmse": float("nan"), "orientation_error_mean": float("nan"),
               "rmse_position": float("nan"), "rmse_orientation": float("nan"),
               "nees": float("nan"), "rmse_landmarks": float("nan"), "matched": 0,
               "true_landmarks": 0 if log.landmarks is None else len(log.landmarks),
               "match_radius": None if log.has_ids else float(match_radius)}
    if len(truth_poses):
        d = truth_poses[:, :2] - est[:, :2]
        dtheta = orientation_errors(truth_poses, est)
        metrics["position_rmse"] = float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
        metrics["position_error_thesis"] = metrics["rmse_position"] = float(np.mean(position_errors(truth_poses, est)))
        metrics["orientation_rmse"] = float(np.sqrt(np.mean(dtheta ** 2)))
        metrics["orientation_error_mean"] = metrics["rmse_orientation"] = float(np.mean(dtheta))
        covs = np.array(truth_cov)
        on_stamp = np.isfinite(covs).all(axis=(1, 2))
        if on_stamp.any():
            values = nees(truth_poses[on_stamp], est[on_stamp], covs[on_stamp])
            if np.isfinite(values).any():
                metrics["nees"] = float(np.nanmean(values))
    matches = np.full(ekf.n_landmarks, -1, np.int64)
    if log.landmarks is not None and ekf.n_landmarks:
        matches = _match_landmarks(ekf, log, log.landmarks, match_radius)
        ok = matches >= 0
        if ok.any():
            err = ekf.landmarks[ok] - log.landmarks[matches[ok], 1:]
            metrics["rmse_landmarks"] = float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))))
            metrics["matched"] = int(ok.sum())
    return LogRun(log, ekf, recorder, np.asarray(times, float), np.asarray(poses, float).reshape(-1, 3), mapper,
                  truth_times, truth_poses, est, metrics, matches)


def _pose_at(ekf: EKFSLAM, stamped: StampedFilter, t: float) -> np.ndarray:
    """The pose estimate at ``t`` >= the filter's time, predicted without changing the filter."""
    if t == stamped.time or stamped.velocity is None or stamped.time is None:
        return ekf.pose
    return motion_model(ekf.pose, ekf.corrected_odometry(stamped.velocity), t - stamped.time, ekf.motion)


def _map(scans, poses: np.ndarray, max_range: float | None, resolution: float, log: RobotLog) -> OccupancyGridMapper:
    longest = max(float(r.max()) for _, _, r in scans)
    max_range = longest if max_range is None else float(max_range)
    if not max_range > 0:
        raise LogError(f"{log.source}: max_range must be > 0 (every ray has range 0?)")
    lo = poses[:, :2].min(axis=0) - max_range
    hi = poses[:, :2].max(axis=0) + max_range
    mapper = OccupancyGridMapper(GridSpec.covering(lo[0], lo[1], hi[0], hi[1], resolution=resolution))
    for (_, angles, ranges), pose in zip(scans, poses, strict=False):
        mapper.update(pose, angles, np.minimum(ranges, max_range), max_range)
    return mapper


def _match_landmarks(ekf: EKFSLAM, log: RobotLog, landmarks: np.ndarray, radius: float) -> np.ndarray:
    true_ids = landmarks[:, 0].astype(np.int64)
    matches = np.full(ekf.n_landmarks, -1, np.int64)
    if log.has_ids:
        index = {int(i): k for k, i in enumerate(true_ids)}
        for slot, lid in enumerate(ekf.slot_ids):
            matches[slot] = index.get(int(lid), -1)
        return matches
    from scipy.optimize import linear_sum_assignment

    d = np.linalg.norm(ekf.landmarks[:, None, :] - landmarks[None, :, 1:], axis=-1)
    rows, cols = linear_sum_assignment(d)
    for r, c in zip(rows, cols, strict=False):
        if d[r, c] <= radius:
            matches[r] = c
    return matches
