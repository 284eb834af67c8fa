"""The renderer's vectorised pieces equal the straightforward computations they replace."""

import math

import numpy as np

from sim.camera import SimCameraConfig, SimDepthCamera, _blow_up, _column_steps, depth_units, pose_from_state
from sim.world import World
from sim.worlds import make_world


def test_column_steps_equal_a_masked_minimum_per_obstacle():
    rng = np.random.default_rng(0)
    for _ in range(50):
        cols, m, rows = int(rng.integers(1, 40)), int(rng.integers(1, 7)), int(rng.integers(1, 60))
        r0 = rng.integers(0, rows + 1, (cols, m))
        value = rng.uniform(0.0, 10.0, (cols, m))
        value[rng.random((cols, m)) < 0.3] = np.inf
        expected = np.full((rows, cols), np.inf)
        for j in range(m):
            np.minimum(expected, value[None, :, j], out=expected, where=np.arange(rows)[:, None] >= r0[None, :, j])
        assert np.array_equal(_column_steps(r0, value, rows).T, expected)


def test_depth_units_round_cap_and_drop_like_the_per_pixel_rule():
    rng = np.random.default_rng(1)
    for cfg in (SimCameraConfig(), SimCameraConfig(max_range_m=60.0, depth_unit_m=0.0001)):
        z = rng.uniform(0.0, cfg.max_range_m * 1.2, (40, 60))
        z[::7, ::3] = np.nan
        z[::5, 1::4] = np.inf
        expected = np.zeros(z.shape, np.uint16)
        ok = np.isfinite(z) & (z >= cfg.min_range_m) & (z <= cfg.max_range_m)
        expected[ok] = np.minimum(np.rint(z[ok] / cfg.depth_unit_m), 65535).astype(np.uint16)
        assert np.array_equal(depth_units(z, cfg), expected)


def test_blow_up_equals_repeating_each_pixel():
    rng = np.random.default_rng(2)
    for step, (h, w) in ((2, (480, 848)), (3, (100, 130)), (4, (17, 23))):
        small = rng.integers(0, 65535, (math.ceil(h / step), math.ceil(w / step))).astype(np.uint16)
        expected = np.repeat(np.repeat(small, step, axis=0), step, axis=1)[:h, :w]
        assert np.array_equal(_blow_up(small, step, h, w), expected)


def _masked_steps(r0: np.ndarray, value: np.ndarray, n_rows: int) -> np.ndarray:
    """The column steps the slow way: one masked minimum per obstacle over the whole image."""
    out = np.full((n_rows, len(r0)), np.inf)
    for j in range(r0.shape[1]):
        np.minimum(out, value[None, :, j], out=out, where=np.arange(n_rows)[:, None] >= r0[None, :, j])
    return out.T


def test_level_render_is_the_same_with_the_masked_minimum(monkeypatch):
    world = World(make_world("random", 3))
    cam = SimDepthCamera(world)
    rng = np.random.default_rng(3)
    poses = []
    for _ in range(12):
        p = world.start + rng.uniform(-2.0, 25.0, 3) * np.array([1.0, 1.0, 0.0])
        p[2] = -rng.uniform(0.3, 4.0)  # through the obstacles and above some of their tops
        poses.append(pose_from_state(0.0, p, rng.uniform(-math.pi, math.pi)))
    fast = [cam.render_depth_m(pose) for pose in poses]
    monkeypatch.setattr("sim.camera._column_steps", _masked_steps)
    for pose, depth in zip(poses, fast):
        assert np.array_equal(cam.render_depth_m(pose), depth)


def test_sensing_cloud_from_the_rendered_pixels_equals_the_frame_path():
    from planner.observation import ObservationConfig
    from sim.camera_sensing import CameraSensing

    world = World(make_world("grid", 2))
    fast, slow = CameraSensing(world, ObservationConfig(), seed=2), CameraSensing(world, ObservationConfig(), seed=2)
    rng = np.random.default_rng(4)
    for i in range(6):
        p = world.start + np.array([0.4 * i, rng.uniform(-0.5, 0.5), 0.0])
        pose = pose_from_state(0.1 * i, p, rng.uniform(-0.5, 0.5))
        a, b = fast._cloud(pose, pose), slow.to_cloud(slow.camera.render(pose), pose)
        assert np.array_equal(a.points_ned_m, b.points_ned_m)
        assert np.array_equal(a.free_ends_ned_m, b.free_ends_ned_m)
        assert np.array_equal(a.sensor_origin_ned_m, b.sensor_origin_ned_m)
        assert a.frame_index == b.frame_index == i and a.stamp_s == b.stamp_s
