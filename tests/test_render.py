"""Episode animation drawing: ellipses, estimate, trajectory, grid panel, frames and files.

``python tests/test_render.py`` renders the demo episode to ``/tmp/demo.gif`` and
``/tmp/demo_last.png``.
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

import cv2
import imageio.v3 as iio
import numpy as np
import pytest

from trajslam_bench.geometry import GridSpec, rotation
from trajslam_bench.planning.bezier import bezier_trajectory
from trajslam_bench.render import (
    PALETTE,
    SIGMA_95,
    Canvas,
    EpisodeAnimator,
    draw_covariance_ellipse,
    draw_estimate,
    draw_grid_panel,
    draw_trajectory,
)
from trajslam_bench.world import World

BG = 255


def _blank(bounds=(0.0, 0.0, 2.0, 2.0), ppm=100.0) -> Canvas:
    c = Canvas(bounds, ppm, margin=0.0)
    c.image[:] = BG
    return c


def _ink(canvas: Canvas) -> np.ndarray:
    """Pixels that are clearly drawn on (anti-aliased fringe ignored)."""
    return (canvas.image.astype(int).sum(axis=2) < 3 * BG - 150)


# --------------------------------------------------------------------------- ellipses
def test_sigma_95_is_the_2d_chi_square_quantile():
    # P(r^2 <= s^2) for a 2-D standard Gaussian is 1 - exp(-s^2 / 2).
    assert 1 - np.exp(-SIGMA_95 ** 2 / 2) == pytest.approx(0.95)


def test_diagonal_ellipse_extent_matches_axes():
    c = _blank()
    sx, sy, n = 0.2, 0.1, 2.0  # semi-axes 0.4 m and 0.2 m -> 40 px and 20 px
    a, b, ang = draw_covariance_ellipse(c, (1.0, 1.0), np.diag([sx ** 2, sy ** 2]), n, (0, 0, 0), 1)
    assert (a, b) == pytest.approx((40.0, 20.0))
    assert ang % 180 == pytest.approx(0.0, abs=1e-9)
    v, u = np.nonzero(_ink(c))
    cu, cv = c.px((1.0, 1.0))
    assert u.max() - cu == pytest.approx(40, abs=1) and cu - u.min() == pytest.approx(40, abs=1)
    assert v.max() - cv == pytest.approx(20, abs=1) and cv - v.min() == pytest.approx(20, abs=1)


def test_rotated_ellipse_extent_and_direction():
    """A +30 deg (counter-clockwise) major axis must point up-right in the image."""
    c = _blank()
    th = np.radians(30.0)
    R = rotation(th)
    cov = R @ np.diag([0.15 ** 2, 0.05 ** 2]) @ R.T
    n = 2.0
    a, b, ang = draw_covariance_ellipse(c, (1.0, 1.0), cov, n, (0, 0, 0), 1)
    assert (a, b) == pytest.approx((30.0, 10.0))
    assert ang % 180 == pytest.approx(30.0)
    ink = _ink(c)
    v, u = np.nonzero(ink)
    # Axis-aligned half-extents of a rotated ellipse: n * sqrt(cov_xx), n * sqrt(cov_yy).
    hx, hy = n * np.sqrt(cov[0, 0]) * 100, n * np.sqrt(cov[1, 1]) * 100
    assert (u.max() - u.min()) / 2 == pytest.approx(hx, abs=1.0)
    assert (v.max() - v.min()) / 2 == pytest.approx(hy, abs=1.0)
    end = c.px(np.array([1.0, 1.0]) + 0.3 * np.array([np.cos(th), np.sin(th)]))
    mirrored = c.px(np.array([1.0, 1.0]) + 0.3 * np.array([np.cos(th), -np.sin(th)]))
    assert ink[end[1] - 1:end[1] + 2, end[0] - 1:end[0] + 2].any()
    assert not ink[mirrored[1] - 2:mirrored[1] + 3, mirrored[0] - 2:mirrored[0] + 3].any()


@pytest.mark.parametrize("cov", [
    [[np.nan, 0], [0, 1]],
    [[1, 0], [0, np.inf]],
    [[1, 0.5], [0.1, 1]],   # not symmetric
    [[1, 2], [2, 1]],       # indefinite
    np.eye(3),              # wrong shape
])
def test_bad_covariance_raises(cov):
    c = _blank()
    before = c.image.copy()
    with pytest.raises(ValueError):
        draw_covariance_ellipse(c, (1.0, 1.0), cov)
    assert np.array_equal(c.image, before)


def test_bad_mean_raises():
    with pytest.raises(ValueError):
        draw_covariance_ellipse(_blank(), (1.0, np.nan), np.eye(2))
    with pytest.raises(ValueError):
        draw_covariance_ellipse(_blank(), (1.0, 1.0, 0.0), np.eye(2))


# --------------------------------------------------------------------------- estimate
def _estimate(n=2):
    x = np.array([1.0, 1.0, 0.3] + [0.5, 1.5, 1.5, 0.5][: 2 * n])
    P = np.eye(3 + 2 * n) * 0.01 ** 2
    return x, P


def test_draw_estimate_draws_landmarks_and_match_lines():
    x, P = _estimate()
    truth = np.array([[0.6, 1.6], [1.5, 0.3], [0.0, 0.0]])
    c = _blank()
    draw_estimate(c, x, P, landmarks_true=truth, matches=[0, np.nan])
    ink = _ink(c)
    for p in (x[:2], x[3:5], x[5:7]):
        q = c.px(p)
        assert ink[q[1] - 2:q[1] + 3, q[0] - 2:q[0] + 3].any()
    # The match line's midpoint is drawn; the unmatched landmark has none.
    mid = c.px((x[3:5] + truth[0]) / 2)
    assert ink[mid[1] - 1:mid[1] + 2, mid[0] - 1:mid[0] + 2].any()
    mid2 = c.px((x[5:7] + truth[1]) / 2)
    assert not ink[mid2[1] - 1:mid2[1] + 2, mid2[0] - 1:mid2[0] + 2].any()


@pytest.mark.parametrize("mutate", [
    lambda x, P: (x[:-1], P),                                   # odd state length
    lambda x, P: (x, P[:-1]),                                   # P shape mismatch
    lambda x, P: (x, np.where(np.eye(len(x)) > 0, np.nan, P)),  # NaN covariance
    lambda x, P: (np.r_[np.nan, x[1:]], P),                     # NaN state
    lambda x, P: (x.reshape(1, -1), P),                         # 2-D state
])
def test_bad_estimate_raises(mutate):
    x, P = _estimate()
    c = _blank()
    before = c.image.copy()
    with pytest.raises(ValueError):
        draw_estimate(c, *mutate(x.copy(), P.copy()))
    assert np.array_equal(c.image, before)


def test_diverged_estimate_draws_without_overflow():
    x = np.array([1e9, -1e9, 0.0, 1.0, 1.0])
    P = np.diag([1e12, 1e12, 1.0, 1e14, 1e-30])
    c = _blank()
    draw_estimate(c, x, P)  # far-off robot, huge and degenerate landmark ellipses
    q = c.px((1.0, 1.0))
    assert _ink(c)[q[1] - 2:q[1] + 3, q[0] - 2:q[0] + 3].any()


def test_bad_matches_raise():
    x, P = _estimate()
    with pytest.raises(ValueError):
        draw_estimate(_blank(), x, P, matches=[0, 1])  # no landmarks_true
    with pytest.raises(ValueError):
        draw_estimate(_blank(), x, P, landmarks_true=np.zeros((2, 2)), matches=[0, 5])
    with pytest.raises(ValueError):
        draw_estimate(_blank(), x, P, landmarks_true=np.zeros((2, 2)), matches=[0])


# --------------------------------------------------------------------------- trajectory
def test_draw_trajectory_dims_past_goals_and_marks_target():
    traj = bezier_trajectory((0.3, 0.3, 0.0), (1.6, 1.5), (0.6, -0.2, -0.4))
    c = _blank()
    draw_trajectory(c, traj.goals, 10, traj.target, control_points=traj.params, start=traj.params[0])
    img = c.image.astype(int)
    past = c.px(traj.goals[3])
    future = c.px(traj.goals[18])
    assert np.abs(img[past[1], past[0]] - PALETTE["trajectory_past"]).max() < 40
    assert np.abs(img[future[1], future[0]] - PALETTE["trajectory"]).max() < 40
    t = c.px(traj.target)
    assert np.abs(img[t[1], t[0]] - PALETTE["trajectory"]).max() < 10
    with pytest.raises(ValueError):
        draw_trajectory(c, traj.goals, 26)
    with pytest.raises(ValueError):
        draw_trajectory(c, traj.goals[:, :1], 0)


# --------------------------------------------------------------------------- grid panel
def test_grid_panel_flips_rows_and_places_cells():
    spec = GridSpec(x0=-0.05, y0=-0.05, resolution=0.005, width=420, height=320)  # 2.1 x 1.6 m
    bounds = (0.0, 0.0, 2.0, 1.5)
    grid = np.full(spec.shape, 127, np.uint8)
    grid[spec.shape[0] // 2:, :] = 255  # upper half of the world (rows grow with y) free
    p = np.array([0.4, 1.2])  # near the top-left of the world
    col, row = spec.to_cell(p)
    grid[row:row + 2, col:col + 2] = 0  # a 2x2 block, like a LIDAR hit
    panel = draw_grid_panel(grid, spec, bounds, px_per_m=150, margin=0.15)
    ref = Canvas(bounds, 150, 0.15)
    assert panel.image.shape == ref.image.shape and panel.image.dtype == np.uint8
    block_centre = spec.to_world([col, row]) + spec.resolution / 2
    u, v = ref.px(block_centre)
    assert (panel.image[v, u] == PALETTE["map_occupied"]).all()
    black = np.argwhere((panel.image == 0).all(axis=2))
    assert np.abs(black.mean(axis=0) - (v, u)).max() <= 1.0
    # The y-flip: world-top is image-top, so the free half is the upper half of the panel.
    top = ref.px((1.0, 1.4))
    bottom = ref.px((1.0, 0.1))
    assert (panel.image[top[1], top[0]] == PALETTE["map_free"]).all()
    assert (panel.image[bottom[1], bottom[0]] == PALETTE["map_unknown"]).all()
    mirrored = ref.px((p[0], bounds[3] - p[1]))
    assert not (panel.image[mirrored[1] - 3:mirrored[1] + 4, mirrored[0] - 3:mirrored[0] + 4] == 0).all(axis=2).any()


@pytest.mark.parametrize("ppm", [150, 60, 25])
def test_grid_panel_keeps_thin_walls_at_coarse_scale(ppm):
    """A 1-cell wall stays visible in every row, wherever it falls between samples."""
    spec = GridSpec(0.0, 0.0, 0.005, 400, 400)
    for col in range(200, 209):
        grid = np.full(spec.shape, 255, np.uint8)
        grid[:, col] = 0
        panel = draw_grid_panel(grid, spec, px_per_m=ppm, margin=0.0)
        black = (panel.image == 0).all(axis=2)
        assert black.any(axis=1).mean() > 0.95, (ppm, col)
        cols = np.flatnonzero(black.any(axis=0))
        x_wall = (col + 0.5) * spec.resolution * ppm
        assert np.abs(cols - x_wall).max() <= 1.0 + 0.5 / (spec.resolution * ppm), (ppm, col)


def test_grid_panel_rejects_wrong_grid():
    spec = GridSpec(0.0, 0.0, 0.01, 50, 40)
    with pytest.raises(ValueError):
        draw_grid_panel(np.zeros((50, 40), np.uint8), spec)
    with pytest.raises(ValueError):
        draw_grid_panel(np.zeros((40, 50), np.float32), spec)


# --------------------------------------------------------------------------- demo episode
def run_demo(out_dir: Path, ticks: int = 60, every: int = 1, seed: int = 12) -> tuple[EpisodeAnimator, float]:
    """Drive the real wall-1 world and animate a simple stand-in estimate.

    The world, its scans and its landmark detections are real. The "estimate" is the true
    pose plus a fixed offset and covariance, the landmarks seen so far plus a small offset,
    and a grid built by drawing the true-pose scan rays into an unknown grid. Each
    trajectory is a Bezier curve from the estimated pose to where the robot will be 25
    ticks later. Returns the animator and the mean drawing time per frame (ms).
    """
    world = World("wall-1")
    world.reset(seed=seed)
    arena, lidar = world.arena, world.lidar_config
    K = 25  # goals per trajectory
    # Simulate K ticks past the last frame so every trajectory has a real end point.
    commands = [(0.2, 0.9)] * 22 + [(0.3, 0.0)] * 23 + [(0.25, 0.5)] * max(0, ticks + K - 45)
    frames = [world.frame] + [world.step(u) for u in commands[: ticks + K - 1]]
    poses = np.array([f.pose_true for f in frames])
    frames = frames[:ticks]

    spec = arena.grid_spec()
    grid = np.full(spec.shape, 127, np.uint8)
    occupied = np.zeros(spec.shape, bool)
    offset = np.array([0.03, -0.02, 0.06])
    pose_cov = np.array([[0.02 ** 2, 0.6 * 0.02 * 0.012, 0.0],
                         [0.6 * 0.02 * 0.012, 0.012 ** 2, 0.0],
                         [0.0, 0.0, 0.04 ** 2]])
    R = rotation(0.5)
    lm_cov = R @ np.diag([0.018 ** 2, 0.009 ** 2]) @ R.T
    landmarks = arena.landmarks
    order: list[int] = []
    anim = EpisodeAnimator(arena, spec, px_per_m=150, fps=10, every=every)
    n_traj = int(np.ceil(len(frames) / K))
    spent = 0.0
    for t, f in enumerate(frames):
        # Mapping at the true pose with the real scan.
        cell = lambda p: tuple(int(v) for v in np.floor((np.asarray(p) - (spec.x0, spec.y0)) / spec.resolution))  # noqa: E731
        a = f.pose_true[2] + f.scan_angles
        for ang, r in zip(a, f.scan_ranges):
            end = f.pose_true[:2] + r * np.array([np.cos(ang), np.sin(ang)])
            cv2.line(grid, cell(f.pose_true[:2]), cell(end), 255, 1)
            if r < lidar.max_range - 1e-6:
                cu, cr = cell(end)
                occupied[max(cr - 1, 0):cr + 1, max(cu - 1, 0):cu + 1] = True
        grid[occupied] = 0
        for i in f.landmark_ids:
            if int(i) not in order:
                order.append(int(i))
        ids = np.array(order, int)
        est_lm = landmarks[ids] + 0.02 * np.stack([np.cos(ids * 1.7), np.sin(ids * 1.7)], axis=1)
        n = len(ids)
        x = np.concatenate([f.pose_true + offset, est_lm.reshape(-1)])
        P = np.zeros((3 + 2 * n, 3 + 2 * n))
        P[:3, :3] = pose_cov
        for j in range(n):
            P[3 + 2 * j:5 + 2 * j, 3 + 2 * j:5 + 2 * j] = lm_cov * (1 + 0.5 * (j % 3))
        k0 = (t // K) * K
        target = poses[k0 + K, :2]
        traj = bezier_trajectory(poses[k0] + offset, target, (0.5, 0.0, 0.0))
        rmse_pose = float(np.hypot(*offset[:2]))
        rmse_lm = float(np.sqrt(np.mean(np.sum((est_lm - landmarks[ids]) ** 2, axis=1)))) if n else float("nan")
        t0 = time.perf_counter()
        anim.add_frame(true_pose=f.pose_true, est_state=x, est_cov=P, grid=grid,
                       goals=traj.goals, goal_index=t - k0, target=traj.target,
                       control_points=traj.params, scan=(f.scan_angles, f.scan_ranges, lidar.max_range),
                       true_path=poses[: t + 1], est_path=poses[: t + 1] + offset, matches=ids,
                       seen=f.landmark_ids,
                       title=f"{arena.name} (seed {seed}): EKF-SLAM exploration",
                       info={"tick": t, "trajectory": f"{t // K + 1}/{n_traj}",
                             "goal": f"{t - k0 + 1}/{K}",
                             "coverage": f"{100 * n / len(landmarks):.0f}%",
                             "RMSE pose": f"{rmse_pose:.3f} m", "RMSE lm": f"{rmse_lm:.3f} m"})
        spent += time.perf_counter() - t0
    anim.save(out_dir / "demo.gif")
    anim.save(out_dir / "demo_last.png")
    return anim, 1000.0 * spent / len(frames)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    anim, ms = run_demo(out, ticks=30)
    return anim, out, ms


@pytest.mark.slow
def test_demo_frames_and_gif(demo):
    anim, out, _ = demo
    assert anim.frame_count == 30
    f = anim.last_frame
    assert f.dtype == np.uint8 and f.shape == anim.frame_shape
    assert f.shape[0] % 16 == 0 and f.shape[1] % 16 == 0
    gif = iio.imread(out / "demo.gif", index=None)
    assert gif.shape[0] == 30
    assert gif.shape[1:3] == f.shape[:2]
    png = iio.imread(out / "demo_last.png")
    assert np.array_equal(png[..., :3], f)


def test_frames_are_rgb(demo):
    """Palette colours (BGR) must appear channel-swapped in the RGB frames, not as is."""
    anim, _, _ = demo
    f = anim.last_frame.astype(int)

    def count(rgb):
        return int((np.abs(f - np.array(rgb)).max(axis=2) <= 8).sum())

    for key in ("estimate", "estimate_landmark", "trajectory"):
        bgr = PALETTE[key]
        assert count(bgr[::-1]) > 20, key
        assert count(bgr) < count(bgr[::-1]) / 5, key


def test_every_and_max_frames_bound_memory():
    world = World("wall-1")
    world.reset(seed=12)
    spec = world.arena.grid_spec(resolution=0.02)
    grid = np.full(spec.shape, 127, np.uint8)
    anim = EpisodeAnimator(world.arena, spec, px_per_m=40, every=2, max_frames=4)
    x, P = np.array([1.0, 1.0, 0.0]), np.eye(3) * 1e-4
    kept = [anim.add_frame(true_pose=(1.0, 1.0, 0.0), est_state=x, est_cov=P, grid=grid) is not None
            for _ in range(20)]
    assert anim.frame_count <= 4
    assert kept[:4] == [True, False, True, False]
    assert anim.every >= 4


def test_add_frame_rejects_bad_input():
    world = World("wall-1")
    world.reset(seed=12)
    spec = world.arena.grid_spec(resolution=0.02)
    grid = np.full(spec.shape, 127, np.uint8)
    anim = EpisodeAnimator(world.arena, spec, px_per_m=40)
    x, P = np.array([1.0, 1.0, 0.0]), np.eye(3) * 1e-4
    with pytest.raises(ValueError):
        anim.add_frame(true_pose=(1.0, np.nan, 0.0), est_state=x, est_cov=P, grid=grid)
    with pytest.raises(ValueError):
        anim.add_frame(true_pose=(1.0, 1.0, 0.0), est_state=x, est_cov=P * np.nan, grid=grid)
    with pytest.raises(ValueError):
        anim.add_frame(true_pose=(1.0, 1.0, 0.0), est_state=x, est_cov=P, grid=grid[:-1])
    with pytest.raises(ValueError):
        anim.add_frame(true_pose=(1.0, 1.0, 0.0), est_state=x, est_cov=P, grid=grid,
                       scan=(np.zeros(3), np.zeros(4), 0.6))
    assert anim.frame_count == 0
    with pytest.raises(ValueError):
        anim.save("/tmp/never.gif")  # no frames


@pytest.mark.slow
def test_save_mp4_works_or_says_what_to_install(demo, tmp_path):
    anim, _, _ = demo
    path = tmp_path / "demo.mp4"
    if importlib.util.find_spec("imageio_ffmpeg") is None:
        with pytest.raises(ImportError, match="imageio-ffmpeg.*gif"):
            anim.save(path)
        assert not path.exists()
    else:
        anim.save(path)
        assert path.stat().st_size > 1000
        assert sum(1 for _ in iio.imiter(path, plugin="FFMPEG")) == anim.frame_count
    with pytest.raises(ValueError, match="unsupported"):
        anim.save(tmp_path / "demo.avi")


if __name__ == "__main__":
    a, ms = run_demo(Path("/tmp"), ticks=60)
    print(f"{a.frame_count} frames of {a.frame_shape}, {ms:.1f} ms per frame -> /tmp/demo.gif, /tmp/demo_last.png")


@pytest.mark.slow
def test_env_rgb_array_draws_the_episode_picture_and_list_mode_one_frame_per_tick():
    import gymnasium as gym

    import trajslam_bench  # noqa: F401  (registers the environments)

    env = gym.make("trajslam_bench/LowLevel-v0", scenario="wall-1", render_mode="rgb_array", n_trajectories=2)
    env.reset(seed=12)
    start = env.render()
    env.step(np.zeros(3, np.float32))
    after = env.render()
    animator = env.unwrapped._video.animator
    assert start.shape == after.shape == animator.frame_shape and after.dtype == np.uint8
    assert np.abs(after.astype(int) - start).mean() > 0.5  # the path, the plan and the map moved on
    assert env.metadata["render_fps"] == 10

    listed = gym.make("trajslam_bench/LowLevel-v0", scenario="wall-1", render_mode="rgb_array_list",
                      n_trajectories=2)
    listed.reset(seed=12)
    assert len(listed.render()) == 1  # the start
    ticks = listed.unwrapped.episode.tick
    listed.step(np.zeros(3, np.float32))
    frames = listed.render()
    assert len(frames) == listed.unwrapped.episode.tick - ticks >= 25 and listed.render() == []
    np.testing.assert_array_equal(frames[-1], after)  # the same episode, the same last picture

    plain = gym.make("trajslam_bench/LowLevel-v0", scenario="wall-1", reward="c2+obstacle", n_trajectories=2)
    plain.reset(seed=12)
    assert plain.render() is None and plain.unwrapped._video is None
    assert type(plain.unwrapped.episode.on_tick).__name__ == "ObstacleCost"  # no drawing observer without a mode


@pytest.mark.slow
def test_record_tick_video_keeps_one_frame_per_control_tick(tmp_path):
    pytest.importorskip("moviepy")
    pytest.importorskip("imageio_ffmpeg")
    import gymnasium as gym

    import trajslam_bench  # noqa: F401
    from trajslam_bench.envs.video import RecordTickVideo

    with pytest.raises(ValueError, match="rgb_array_list"):
        RecordTickVideo(gym.make("trajslam_bench/LowLevel-v0", render_mode="rgb_array"), str(tmp_path))
    env = RecordTickVideo(gym.make("trajslam_bench/LowLevel-v0", scenario="landmarks-15", n_trajectories=2,
                                   render_mode="rgb_array_list"), str(tmp_path / "videos"), disable_logger=True)
    env.reset(seed=12)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(3, np.float32))
        done = terminated or truncated
    ticks = env.unwrapped.episode.tick
    assert ticks >= 50 and len(env.recorded_frames) == ticks + 1  # the start and every 0.1 s tick
    env.close()
    (video,) = (tmp_path / "videos").glob("*.mp4")
    frames = sum(1 for _ in iio.imiter(video, plugin="FFMPEG"))
    assert frames >= ticks  # >= 5 s at 10 fps (MoviePy may leave out the very last frame)
