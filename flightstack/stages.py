"""Building blocks of the flight application: latest-value channels that carry their age, and the map stage
(depth frames → point clouds → the rolling voxel map, thread-safe so that it can run off the event loop)."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import numpy as np

from perception.frames import quat_from_yaw
from perception.pointcloud import DepthToCloud, PoseHistory
from perception.types import DepthFrame, PointCloud, Pose
from perception.voxelmap import RollingVoxelMap, VoxelMapConfig

T = TypeVar("T")


class Latest(Generic[T]):
    """The newest value of one stage's output and when it was made: readers take the latest and judge its age
    instead of queueing behind old values (a stage that stalls shows as an old value, never as a backlog)."""

    def __init__(self, value: T | None = None, stamp_s: float = math.nan) -> None:
        self.value, self.stamp_s = value, stamp_s
        self.count = 0

    def put(self, value: T, stamp_s: float) -> None:
        self.value, self.stamp_s = value, float(stamp_s)
        self.count += 1

    def age_s(self, now_s: float) -> float:
        """Seconds since the value was made; inf before the first."""
        return math.inf if math.isnan(self.stamp_s) else now_s - self.stamp_s


class FrameSource(Protocol):
    """Depth frames on the application's clock: a D455 (``perception.realsense.RealSenseSource``), a recording,
    or the simulator's camera. ``read`` blocks until the next frame (None: none came in time); it runs in an
    executor thread."""

    def read(self) -> DepthFrame | None: ...

    def close(self) -> None: ...


def level_pose(stamp_s: float, pos_ned_m: np.ndarray, yaw_rad: float) -> Pose:
    """A pose from telemetry's position and heading (roll and pitch left out: the camera's tilt on a multicopter
    at planning speeds is a few degrees)."""
    return Pose(float(stamp_s), np.asarray(pos_ned_m, dtype=float).copy(), quat_from_yaw(float(yaw_rad)))


@dataclass(frozen=True)
class MapWindow:
    """The planner's view of the map about a position: occupancy, where it is, what the camera has observed and
    every cell that has held a return (``Observation`` layers)."""

    stamp_s: float
    o_map: np.ndarray
    origin_ned_m: np.ndarray
    o_known: np.ndarray
    o_struck: np.ndarray
    frames: int = 0
    """Frames fused into the map when it was cut (a replay fuses as many before it cuts the same window)."""


class MapStage:
    """Frames in, windows out. ``integrate`` places each frame with the pose telemetry gave for its stamp (poses
    are pushed as telemetry arrives); ``window`` cuts the planner's window. Both take the lock: integration runs
    on the map thread while the planner thread reads."""

    def __init__(self, to_cloud: DepthToCloud, map_cfg: VoxelMapConfig, shape: tuple[int, int, int], res_m: float,
                 swept_radius_m: float) -> None:
        if abs(map_cfg.res_m - res_m) > 1e-9:
            raise ValueError(f"voxel map resolution {map_cfg.res_m} m differs from the observation's {res_m} m")
        self.to_cloud, self.shape, self.res_m, self.swept_radius_m = to_cloud, tuple(shape), res_m, swept_radius_m
        self.map = RollingVoxelMap(map_cfg)
        self.poses = PoseHistory(span_s=5.0)
        self.frames = 0
        self.unplaced = 0
        """Frames dropped because no pose covered their stamp (telemetry late or the frame too old)."""
        self.on_fused: Callable[[int, DepthFrame, Pose, PointCloud], None] | None = None
        """Called on the map thread after each frame is fused: (sequence number, frame, pose, cloud)."""
        self._lock = threading.Lock()

    def push_pose(self, pose: Pose) -> None:
        with self._lock:
            self.poses.push(pose)

    def integrate(self, frame: DepthFrame) -> bool:
        """Fuse one frame; False if no pose covers its stamp (it is dropped, counted in ``unplaced``)."""
        with self._lock:
            pose = self.poses.at(frame.stamp_s)
        if pose is None:
            self.unplaced += 1
            return False
        cloud = self.to_cloud(frame, pose)  # the heavy part, outside the lock
        seq = self.fuse(cloud, pose)
        if self.on_fused is not None:
            self.on_fused(seq, frame, pose, cloud)
        return True

    def fuse(self, cloud: PointCloud, pose: Pose) -> int:
        """Fuse a cloud taken at ``pose`` (what ``integrate`` does once it has both; a replay gives both
        itself). Returns the frame's sequence number (1, 2, ...)."""
        with self._lock:
            self.map.move_to(pose.pos_ned_m)
            self.map.integrate(cloud)
            self.map.mark_known(pose.pos_ned_m, self.swept_radius_m)
            self.frames += 1
            return self.frames

    def window(self, stamp_s: float, pos_ned_m: np.ndarray) -> MapWindow:
        with self._lock:
            self.map.move_to(pos_ned_m)
            o_map, origin = self.map.window(pos_ned_m, self.shape, self.res_m)
            known = self.map.known_window(pos_ned_m, self.shape, self.res_m)
            struck = self.map.struck_window(pos_ned_m, self.shape, self.res_m)
            frames = self.frames
        return MapWindow(stamp_s, o_map, origin, known, struck, frames)
