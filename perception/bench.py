"""Perception timings (``flightstack bench perception``): medians over many frames, one thread.

``bench_perception(frames, render)`` returns a JSON-able dict of milliseconds per frame. ``render(i)`` gives
frame i and the vehicle pose at it; the CLI passes ``sim.camera.bench_renderer()`` (the simulated D455 flying
through a random world), whose own time is ``sim_camera_ms``. Without it (perception must not import ``sim``),
an analytic scene stands in (ground plane and pillars) and ``sim_camera_ms`` is None.

One thread: Open3D is limited with ``open3d.utility.set_max_threads(1)`` here; numpy's BLAS reads its thread
count at import, so the caller sets ``OMP_NUM_THREADS=1`` (and ``OPENBLAS_NUM_THREADS=1``) before Python starts.
The result says which were in force.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from perception.frames import CameraMount, camera_to_ned, quat_from_yaw
from perception.pointcloud import DepthToCloud, PointCloudConfig, backproject_numpy, backproject_o3d
from perception.types import CameraIntrinsics, DepthFrame, Pose
from perception.voxelmap import RollingVoxelMap, VoxelMapConfig

Renderer = Callable[[int], "tuple[DepthFrame, Pose]"]


def analytic_renderer(seed: int = 0) -> Renderer:
    """A D455-sized scene without the simulator: ground 1.5 m below, pillars at 1–8 m, sky without data."""
    intr = CameraIntrinsics.from_fov(848, 480, math.radians(87.0), math.radians(58.0))
    rng = np.random.default_rng(seed)
    yn = (np.arange(intr.height) - intr.cy) / intr.fy
    with np.errstate(divide="ignore"):
        ground = np.where(yn > 0, 1.5 / yn, 0.0)[:, None] * np.ones((1, intr.width))
    ground[ground > 10.0] = 0.0

    def render(i: int) -> tuple[DepthFrame, Pose]:
        z = ground.copy()
        for _ in range(8):  # pillars: vertical strips in front of the ground
            u0 = int(rng.integers(0, intr.width - 20))
            width = int(rng.integers(10, 120))
            depth = rng.uniform(1.0, 8.0)
            strip = z[:, u0:u0 + width]
            strip[(strip == 0) | (strip > depth)] = depth
        frame = DepthFrame(i / 30.0, np.rint(z * 1000).astype(np.uint16), 0.001, intr, i, "analytic")
        return frame, Pose(i / 30.0, np.array([0.1 * i, 0.0, -1.5]), quat_from_yaw(0.0))

    return render


def _median_ms(samples: list[float]) -> float:
    return round(float(np.median(samples)) * 1e3, 3)


def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def bench_perception(frames: int = 60, render: Renderer | None = None) -> dict[str, Any]:
    """Milliseconds per frame (medians over ``frames`` >= 50) of each perception stage; see the module doc."""
    import open3d as o3d

    frames = max(int(frames), 50)
    threads_before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        return _bench(frames, render, o3d)
    finally:
        o3d.utility.set_max_threads(threads_before)


class _Stages:
    """Everything the bench keeps across frames: the cloud stages and the two maps (stride 2 and full)."""

    def __init__(self, o3d: Any):
        self.o3d = o3d
        self.mount = CameraMount()
        self.cfg2, self.cfg1 = PointCloudConfig(stride_px=2), PointCloudConfig(stride_px=1)
        self.to_cloud2, self.to_cloud1 = DepthToCloud(self.cfg2, self.mount), DepthToCloud(self.cfg1, self.mount)
        self.map2, self.map1 = RollingVoxelMap(VoxelMapConfig()), RollingVoxelMap(VoxelMapConfig())
        self.rng = np.random.default_rng(0)

    def time_frame(self, frame: DepthFrame, pose: Pose) -> tuple[dict[str, float], tuple[int, int]]:
        """Seconds per stage for one frame, and the frame's (hits, free ends) counts."""
        o3d, depth_m, out = self.o3d, frame.depth_m(), {}
        grid = self.to_cloud2.grid(frame.intrinsics)
        out["backproject_o3d"] = _timed(lambda: backproject_o3d(frame, self.cfg1))[0]
        out["backproject_numpy"] = _timed(lambda: backproject_numpy(depth_m, frame.intrinsics, self.cfg1))[0]
        out["backproject_o3d_stride2"] = _timed(lambda: backproject_o3d(frame, self.cfg2))[0]
        out["backproject_numpy_stride2"] = _timed(
            lambda: backproject_numpy(depth_m, frame.intrinsics, self.cfg2, grid))[0]

        def update(to_cloud: DepthToCloud, vmap: RollingVoxelMap) -> Any:
            cloud = to_cloud(frame, pose)
            vmap.move_to(pose.pos_ned_m)
            vmap.integrate(cloud)
            return cloud

        out["frame_to_map"], cloud = _timed(lambda: update(self.to_cloud2, self.map2))
        out["frame_to_map_full_res"], cloud1 = _timed(lambda: update(self.to_cloud1, self.map1))
        origin, vmap = self.map2.origin_ned_m, self.map2
        out["voxelize_numpy"] = _timed(lambda: _voxelize_numpy(cloud.points_ned_m, origin, vmap))[0]
        out["o3d_voxelgrid"] = _timed(lambda: _o3d_voxelgrid(o3d, cloud.points_ned_m, origin, vmap))[0]
        out["o3d_voxelgrid_full_res"] = _timed(lambda: _o3d_voxelgrid(o3d, cloud1.points_ned_m, origin, vmap))[0]
        out["o3d_frame_to_voxelgrid"] = _timed(
            lambda: _o3d_frame_to_voxelgrid(o3d, frame, pose, self.mount, self.cfg2, origin, vmap))[0]
        out["local_window"] = _timed(lambda: vmap.window(pose.pos_ned_m, (100, 100, 10), 0.1))[0]
        queries = pose.pos_ned_m + self.rng.uniform(-4.0, 4.0, (1000, 3)) * [1.0, 1.0, 0.1]
        out["distance_query"] = _timed(lambda: vmap.distance(queries))[0]  # includes the k-d tree rebuild
        out["distance_field"] = _timed(vmap.distance_field)[0]
        return out, (len(cloud.points_ned_m), len(cloud.free_ends_ned_m))


def _bench(frames: int, render: Renderer | None, o3d: Any) -> dict[str, Any]:
    source = render or analytic_renderer()
    stages = _Stages(o3d)
    times: dict[str, list[float]] = {}
    counts = []
    for i in range(frames):
        dt, (frame, pose) = _timed(lambda i=i: source(i))
        per_stage, n = stages.time_frame(frame, pose)
        for k, v in {"sim_camera": dt, **per_stage}.items():
            times.setdefault(k, []).append(v)
        counts.append(n)
    out: dict[str, Any] = {f"{k}_ms": _median_ms(v) for k, v in times.items()}
    if render is None:
        out["sim_camera_ms"] = None
    for base in ("o3d_voxelgrid", "o3d_frame_to_voxelgrid"):
        out[f"frame_to_map_vs_{base}"] = round(out[f"{base}_ms"] / out["frame_to_map_ms"], 2)
    out["voxelize_numpy_vs_o3d_voxelgrid"] = round(out["o3d_voxelgrid_ms"] / out["voxelize_numpy_ms"], 2)
    hits, ends = np.median(np.array(counts), axis=0)
    out.update(frames=frames, source="renderer" if render else "analytic", points_per_frame=int(hits),
               free_ends_per_frame=int(ends), open3d_threads=1, omp_num_threads=os.environ.get("OMP_NUM_THREADS"))
    return out


def _voxelize_numpy(points: np.ndarray, origin: np.ndarray, vmap: RollingVoxelMap) -> np.ndarray:
    """Hits only, into a window bitmap: the like-for-like counterpart of Open3D's VoxelGrid."""
    p = points.T  # (3, n) contiguous: the cloud's points are a transposed view
    n = vmap.shape
    lin = np.zeros(p.shape[1], np.int64)
    ok = np.ones(p.shape[1], bool)
    for a, scale in enumerate((n[1] * n[2], n[2], 1)):
        c = np.floor((p[a] - np.float32(origin[a])) * np.float32(1.0 / vmap.cfg.res_m)).astype(np.int64)
        ok &= (c >= 0) & (c < n[a])
        lin += c * scale
    grid = np.zeros(int(np.prod(n)), bool)
    grid[lin[ok]] = True
    return grid.reshape(n)


def _o3d_voxelgrid(o3d: Any, points: np.ndarray, origin: np.ndarray, vmap: RollingVoxelMap) -> Any:
    """Open3D's VoxelGrid of the window's points. ``create_from_point_cloud_within_bounds`` keeps points outside
    the bounds (Open3D 0.20), so the cloud is cropped first."""
    size = np.array(vmap.shape) * vmap.cfg.res_m
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    box = o3d.geometry.AxisAlignedBoundingBox(origin, origin + size - 1e-9)
    return o3d.geometry.VoxelGrid.create_from_point_cloud_within_bounds(pcd.crop(box), vmap.cfg.res_m,
                                                                        origin, origin + size)


def _o3d_frame_to_voxelgrid(o3d: Any, frame: DepthFrame, pose: Pose, mount: CameraMount, cfg: PointCloudConfig,
                            origin: np.ndarray, vmap: RollingVoxelMap) -> Any:
    """The all-Open3D way from a depth frame to voxels (no free space): depth image → cloud in NED → VoxelGrid."""
    r, t = camera_to_ned(pose, mount)
    world_to_cam = np.eye(4)
    world_to_cam[:3, :3], world_to_cam[:3, 3] = r.T, -r.T @ t
    intr = frame.intrinsics
    pcd = o3d.geometry.PointCloud.create_from_depth_image(
        o3d.geometry.Image(frame.depth), o3d.camera.PinholeCameraIntrinsic(
            intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy),
        world_to_cam, depth_scale=1.0 / frame.depth_scale_m, depth_trunc=cfg.max_depth_m, stride=cfg.stride_px)
    size = np.array(vmap.shape) * vmap.cfg.res_m
    box = o3d.geometry.AxisAlignedBoundingBox(origin, origin + size - 1e-9)
    return o3d.geometry.VoxelGrid.create_from_point_cloud_within_bounds(pcd.crop(box), vmap.cfg.res_m,
                                                                        origin, origin + size)
