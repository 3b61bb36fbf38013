"""EKF-SLAM estimation layer: filter, data association, noise calibration, traces.

The filter works on any odometry + range-bearing stream; nothing here needs the world::

    import numpy as np
    from trajslam_bench.estimation import EKFSLAM

    ekf = EKFSLAM(x0=(0.0, 0.0, 0.0), noise="calibrated", dt=0.1)   # or Q= (or Q_density=), R= arrays
    for odometry, observations in stream:          # (v, w) and (k, 2) rows of (range, bearing)
        tick = ekf.step(odometry, observations)    # predict + associate/update each + checks
        reward_c1 = -tick.trace_K                  # sum of trace(K) over the tick's updates
        reward_c2 = -tick.trace_P                  # trace(P) after the tick
    pose, landmarks, P = ekf.pose, ekf.landmarks, ekf.covariance

``step(u, z, dt=...)`` predicts over any interval (``dt=0``: no prediction, for measurements
sharing a stamp); :class:`StampedFilter` feeds a log with its own timestamps. With the true
landmark ids (``known_correspondence=True``) pass ``landmark_ids=`` to :meth:`EKFSLAM.step`;
``ekf.slot_ids`` maps state slots back to ids. :class:`TraceRecorder` records a run to
``.npz``, :func:`replay` re-runs it offline exactly, :func:`rerun` runs another filter on its
data, :mod:`.consistency` scores NEES / NIS and fits the odometry noise and scale. Invalid inputs
(non-finite odometry or observations, bearings with ``|b| > 2 pi``, observations not shaped
``(k, 2)``, negative intervals) and a covariance that stops being positive definite raise
:class:`EstimationError`. The per-observation work of the filter runs
in numba-compiled kernels (:mod:`.kernels`) when numba is importable and in numpy otherwise
(:mod:`.corrections`; :mod:`.textbook` is the dense reference the versions are checked against);
``EKFSLAM(backend=...)`` chooses.
"""

from .association import (CHI2_2DOF_95, CHI2_2DOF_99, CHI2_2DOF_9999, Association, mahalanobis_linearized,
                          mahalanobis_to_landmarks, nearest_within_gate)
from .consistency import (chi2_interval, consistency_summary, episode_interval, estimate_control_noise,
                          fit_odometry_noise, fit_odometry_scale, gated_nis_mean, nees, odometry_residuals,
                          trace_consistency, true_nis)
from .ekf_slam import EKFSLAM, EstimationError, NotPositiveDefiniteError, TickSummary
from .models import MOTION_MODELS
from .stamp_association import ASSOCIATIONS, JointInnovation, StampDecision, exclusive_nearest, jcbb
from .stamped import StampedFilter
from .synthetic import KinematicFrame, KinematicStream
from .trace import TRACE_KEYS, TraceRecorder, filter_from_trace, load_trace, replay, rerun

__all__ = ["EKFSLAM", "EstimationError", "NotPositiveDefiniteError", "TickSummary", "Association", "StampedFilter",
           "MOTION_MODELS", "CHI2_2DOF_95", "CHI2_2DOF_99", "CHI2_2DOF_9999", "mahalanobis_to_landmarks",
           "mahalanobis_linearized", "nearest_within_gate", "ASSOCIATIONS", "StampDecision", "exclusive_nearest",
           "jcbb", "JointInnovation",
           "nees", "chi2_interval", "episode_interval", "consistency_summary", "estimate_control_noise",
           "odometry_residuals",
           "fit_odometry_noise", "fit_odometry_scale", "gated_nis_mean", "true_nis", "trace_consistency",
           "KinematicStream", "KinematicFrame", "TraceRecorder", "load_trace", "replay", "rerun", "filter_from_trace",
           "TRACE_KEYS"]
