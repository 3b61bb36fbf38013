"""Top-down pictures and episode animations drawn with OpenCV (no OpenGL backend needed)."""

from trajslam_bench.render.topdown import Canvas, draw_arena, draw_scan, draw_pose, arena_picture
from trajslam_bench.render.animation import EpisodeAnimator
from trajslam_bench.render.layers import (
    PALETTE,
    SIGMA_95,
    draw_covariance_ellipse,
    draw_estimate,
    draw_grid_panel,
    draw_path,
    draw_trajectory,
)

__all__ = [
    "Canvas", "draw_arena", "draw_scan", "draw_pose", "arena_picture",
    "PALETTE", "SIGMA_95", "EpisodeAnimator", "draw_covariance_ellipse", "draw_estimate",
    "draw_grid_panel", "draw_path", "draw_trajectory",
]
