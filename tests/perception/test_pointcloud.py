import math

import numpy as np
import pytest

from perception.frames import CameraMount, quat_from_yaw, yaw_from_quat
from perception.pointcloud import (
    DepthToCloud,
    PointCloudConfig,
    PoseHistory,
    backproject_numpy,
    backproject_o3d,
)
from perception.types import DepthFrame, Pose


def _pose(t=0.0, pos=(0.0, 0.0, -1.5), yaw=0.0):
    return Pose(t, np.array(pos, dtype=float), quat_from_yaw(yaw))


def test_numpy_and_open3d_back_projections_agree(wall_frame):
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.2, 8.0, (480, 848))
    depth[rng.random((480, 848)) < 0.1] = 0.0  # holes
    frame = wall_frame(depth)
    cfg = PointCloudConfig(stride_px=2)
    a = backproject_numpy(frame.depth_m(), frame.intrinsics, cfg)
    b = backproject_o3d(frame, cfg)
    assert len(a) > 10000 and a.shape == b.shape
    np.testing.assert_allclose(a, b, atol=2e-5)
    assert a[:, 2].min() >= cfg.min_depth_m and a[:, 2].max() <= cfg.max_depth_m


def test_truncation_hits_and_free_ends(wall_frame, d455):
    z = np.zeros((480, 848))
    z[:, :200] = 0.5  # too near: dropped
    z[:, 200:400] = 3.0  # a surface
    z[:, 400:600] = 8.0  # beyond 6 m: free up to 6 m, not a surface
    cloud = DepthToCloud(PointCloudConfig(stride_px=2), CameraMount(offset_frd_m=(0.0, 0.0, 0.0)))(
        wall_frame(z), _pose())
    assert len(cloud.points_ned_m) == 100 * 240 and len(cloud.free_ends_ned_m) == 100 * 240
    np.testing.assert_allclose(cloud.points_ned_m[:, 0], 3.0, atol=1e-6)  # optical z = north for yaw 0
    np.testing.assert_allclose(cloud.free_ends_ned_m[:, 0], 6.0, atol=1e-5)
    np.testing.assert_allclose(cloud.sensor_origin_ned_m, [0.0, 0.0, -1.5])


def test_cloud_is_placed_with_mount_and_pose(wall_frame):
    frame = wall_frame(3.0)
    pose = _pose(pos=(10.0, 5.0, -1.5), yaw=math.pi / 2)  # facing east
    cloud = DepthToCloud(PointCloudConfig(), CameraMount(offset_frd_m=(0.1, 0.0, 0.0)))(frame, pose)
    np.testing.assert_allclose(cloud.points_ned_m[:, 1], 5.0 + 0.1 + 3.0, atol=1e-5)
    assert np.ptp(cloud.points_ned_m[:, 0]) > 4.0 and np.ptp(cloud.points_ned_m[:, 2]) > 2.0  # a wall, not a dot
    np.testing.assert_allclose(cloud.sensor_origin_ned_m, [10.0, 5.1, -1.5], atol=1e-12)


def test_open3d_backend_gives_the_same_cloud(wall_frame):
    z = np.where(np.arange(848)[None, :] < 424, 2.5, 9.0) * np.ones((480, 1))
    pose = _pose(pos=(1.0, 2.0, -1.0), yaw=0.4)
    a = DepthToCloud(PointCloudConfig(backend="numpy"))(wall_frame(z), pose)
    b = DepthToCloud(PointCloudConfig(backend="open3d"))(wall_frame(z), pose)
    for x, y in ((a.points_ned_m, b.points_ned_m), (a.free_ends_ned_m, b.free_ends_ned_m)):
        assert len(x) > 1000
        np.testing.assert_allclose(np.sort(x, axis=0), np.sort(y, axis=0), atol=1e-4)


def test_wrong_depth_layout_is_a_value_error_naming_the_expected(d455, wall_frame):
    with pytest.raises(ValueError, match="uint16"):
        DepthFrame(0.0, np.zeros((480, 848), np.float32), 0.001, d455, 0, "test")
    with pytest.raises(ValueError, match=r"\(480, 848\)"):
        DepthFrame(0.0, np.zeros((240, 424), np.uint16), 0.001, d455, 0, "test")
    with pytest.raises(ValueError, match="float"):
        DepthToCloud().from_depth_m(np.zeros((480, 848), np.uint16), d455, 0.0, _pose())
    with pytest.raises(ValueError, match=r"\(480, 848\)"):
        backproject_numpy(np.zeros((480, 847)), d455, PointCloudConfig())


def test_nan_and_zero_depth_give_an_empty_cloud(d455):
    to_cloud = DepthToCloud()
    for depth in (np.zeros((480, 848)), np.full((480, 848), np.nan)):
        cloud = to_cloud.from_depth_m(depth, d455, 0.0, _pose())
        assert len(cloud.points_ned_m) == 0 and len(cloud.free_ends_ned_m) == 0
    cloud = to_cloud.from_depth_m(np.full((480, 848), np.inf), d455, 0.0, _pose())
    assert len(cloud.points_ned_m) == 0 and len(cloud.free_ends_ned_m) == 424 * 240  # inf: free up to 6 m
    np.testing.assert_allclose(np.linalg.norm(cloud.free_ends_ned_m - cloud.sensor_origin_ned_m, axis=1).min(), 6.0,
                               rtol=1e-5)


def test_pose_history_interpolates_position_and_attitude():
    h = PoseHistory(span_s=1.0)
    h.push(_pose(0.00, (0.0, 0.0, -1.0), 0.0))
    h.push(_pose(0.02, (0.2, -0.4, -1.2), math.radians(90)))
    mid = h.at(0.01)
    np.testing.assert_allclose(mid.pos_ned_m, [0.1, -0.2, -1.1], atol=1e-12)
    assert math.degrees(yaw_from_quat(mid.q_ned_frd)) == pytest.approx(45.0, abs=1e-9)
    quarter = h.at(0.005)
    assert math.degrees(yaw_from_quat(quarter.q_ned_frd)) == pytest.approx(22.5, abs=1e-9)
    assert h.at(0.02).pos_ned_m[0] == pytest.approx(0.2)
    assert h.at(-0.001) is None and h.at(0.021) is None  # no extrapolation


def test_pose_history_keeps_its_span_and_order():
    h = PoseHistory(span_s=0.1)
    for k in range(100):
        h.push(_pose(k * 0.02, (k * 0.02, 0.0, 0.0)))
    lo, hi = h.span
    assert hi == pytest.approx(1.98) and 0.1 <= hi - lo <= 0.12
    assert h.at(hi - 0.1) is not None and h.at(hi - 0.2) is None
    with pytest.raises(ValueError, match="older"):
        h.push(_pose(1.0))
    h.push(_pose(1.98, (5.0, 0.0, 0.0)))  # same stamp replaces
    assert h.at(1.98).pos_ned_m[0] == 5.0
