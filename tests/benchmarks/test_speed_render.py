"""Speed of drawing the episode animation (pytest-benchmark).

Run: ``python -m pytest tests/benchmarks/test_speed_render.py --benchmark-enable --benchmark-only``.

``render demo``: the 30-frame wall-1 demo of ``tests/test_render.py`` (real world, scans and
detections; a stand-in estimate), saved as GIF and PNG. The benchmark times the whole demo;
``extra_info["draw_ms_per_frame"]`` is the drawing alone (``EpisodeAnimator.add_frame``), the
figure that matters for ``trajslam-bench run --render``. Goal: under 150 ms per frame.
"""

from __future__ import annotations

import numpy as np
from test_render import run_demo

FRAMES = 30


def test_render_demo_wall_1(benchmark, tmp_path):
    draw_ms = []

    def demo():
        anim, ms = run_demo(tmp_path, ticks=FRAMES)
        draw_ms.append(ms)
        return anim

    benchmark.group = f"render demo (wall-1, {FRAMES} frames)"
    anim = benchmark.pedantic(demo, rounds=3, iterations=1)
    benchmark.extra_info.update({"frames": FRAMES, "frame_shape": list(anim.frame_shape),
                                 "draw_ms_per_frame": round(float(np.median(draw_ms)), 2)})
    assert anim.frame_count == FRAMES and (tmp_path / "demo.gif").is_file()
