"""Top-down pictures drawn with OpenCV (no OpenGL backend needed)."""

from trajslam_bench.render.topdown import Canvas, draw_arena, draw_scan, draw_pose, arena_picture

__all__ = ["Canvas", "draw_arena", "draw_scan", "draw_pose", "arena_picture"]
