"""The picture of a log run: the map, the paths, the landmarks with their covariance ellipses."""

from __future__ import annotations

import numpy as np

from trajslam_bench.render import PALETTE, SIGMA_95, Canvas, draw_estimate, draw_grid_panel, draw_path

from .runner import LogRun

__all__ = ["log_picture"]


def log_picture(run: LogRun, px_per_m: float = 200.0, margin: float = 0.15) -> Canvas:
    """Top-down picture of ``run``: the occupancy grid (when the log has scans), the true path
    (grey) and the estimated one (blue), the true landmarks (grey dots), the estimated ones
    with their 95 % ellipses and a line to the true landmark each is matched to, and the
    final pose with its 95 % position ellipse. ``canvas.save("map.png")`` writes it."""
    ekf = run.ekf
    points = [run.poses[:, :2], ekf.landmarks, ekf.pose[None, :2]]
    if len(run.truth_poses):
        points.append(run.truth_poses[:, :2])
    if run.log.landmarks is not None:
        points.append(run.log.landmarks[:, 1:])
    xy = np.vstack([p for p in points if len(p)])
    bounds = (float(xy[:, 0].min()), float(xy[:, 1].min()), float(xy[:, 0].max()), float(xy[:, 1].max()))
    if run.mapper is not None:
        spec = run.mapper.spec
        bounds = (min(bounds[0], spec.x0), min(bounds[1], spec.y0),
                  max(bounds[2], spec.x0 + spec.width * spec.resolution),
                  max(bounds[3], spec.y0 + spec.height * spec.resolution))
        canvas = draw_grid_panel(run.mapper.grid, spec, bounds, px_per_m, margin)
    else:
        canvas = Canvas(bounds, px_per_m, margin)
    if len(run.truth_poses):
        draw_path(canvas, run.truth_poses, PALETTE["truth"], 1)
    draw_path(canvas, run.poses, PALETTE["estimate"], 1)
    truth_xy = None
    if run.log.landmarks is not None:
        truth_xy = run.log.landmarks[:, 1:]
        for p in canvas.px(truth_xy):
            canvas.image[max(p[1] - 2, 0):p[1] + 3, max(p[0] - 2, 0):p[0] + 3] = PALETTE["truth_landmark"]
    draw_estimate(canvas, ekf.state, ekf.covariance, n_sigma=SIGMA_95, landmarks_true=truth_xy,
                  matches=run.matches if truth_xy is not None else None)
    canvas.text(f"{run.log.source}: {ekf.n_landmarks} landmarks, 95 % ellipses", (6, 16), 0.4, PALETTE["text"])
    return canvas
