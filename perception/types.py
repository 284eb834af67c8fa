"""Perception messages: flat frozen dataclasses, timestamp first, units in the field names.

A depth source (the RealSense D455, a recording, or the simulated camera) emits :class:`DepthFrame`; telemetry
gives :class:`Pose`; the point-cloud stage turns a frame and the pose at its stamp into a :class:`PointCloud` in
local NED, which the rolling voxel map integrates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (pixels) of a depth image; pixel (u, v) looks along ((u - cx) / fx, (v - cy) / fy, 1)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"camera intrinsics must have positive size and focal lengths, got {self}")

    @staticmethod
    def from_fov(width: int, height: int, hfov_rad: float, vfov_rad: float) -> CameraIntrinsics:
        """Intrinsics of an ideal camera with the given fields of view, principal point at the image centre."""
        fx = (width / 2.0) / math.tan(hfov_rad / 2.0)
        fy = (height / 2.0) / math.tan(vfov_rad / 2.0)
        return CameraIntrinsics(width, height, fx, fy, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def hfov_rad(self) -> float:
        return 2.0 * math.atan(self.width / (2.0 * self.fx))

    @property
    def vfov_rad(self) -> float:
        return 2.0 * math.atan(self.height / (2.0 * self.fy))


@dataclass(frozen=True, eq=False)
class DepthFrame:
    """One depth image from a depth source, in the stack's clock."""

    stamp_s: float
    """Capture time on the stack's clock (s)."""
    depth: np.ndarray
    """(height, width) uint16 depth units along the optical axis (z, not range); 0 = no data."""
    depth_scale_m: float
    """Metres per depth unit (the D455 default is 0.001)."""
    intrinsics: CameraIntrinsics
    frame_index: int
    """The source's frame counter (device frame number, or the index in a recording)."""
    source: str
    """Where it came from: 'realsense:<serial>', 'playback:<file>', 'sim'."""

    def __post_init__(self) -> None:
        expected = (self.intrinsics.height, self.intrinsics.width)
        check_depth_image(self.depth, expected)
        if not (self.depth_scale_m > 0.0 and math.isfinite(self.depth_scale_m)):
            raise ValueError(f"depth_scale_m must be a positive number of metres per unit, got {self.depth_scale_m}")

    def depth_m(self) -> np.ndarray:
        """The depth image in metres (float32; 0 = no data)."""
        return self.depth.astype(np.float32) * np.float32(self.depth_scale_m)


def check_depth_image(depth: object, expected_shape: tuple[int, int]) -> None:
    """Raise ``ValueError`` naming the expected layout unless ``depth`` is a (H, W) uint16 array of that shape."""
    if not isinstance(depth, np.ndarray):
        raise ValueError(f"depth must be a numpy array of shape {expected_shape} and dtype uint16, "
                         f"got {type(depth).__name__}")
    if depth.dtype != np.uint16:
        raise ValueError(f"depth must have dtype uint16 (z16 depth units), got {depth.dtype}")
    if depth.shape != tuple(expected_shape):
        raise ValueError(f"depth must have shape {tuple(expected_shape)} (height, width) to match the intrinsics, "
                         f"got {depth.shape}")


@dataclass(frozen=True, eq=False)
class Pose:
    """Vehicle pose in local NED."""

    stamp_s: float
    pos_ned_m: np.ndarray
    """(3,) position of the body origin."""
    q_ned_frd: np.ndarray
    """(4,) unit quaternion (w, x, y, z) rotating body FRD vectors into NED: v_ned = R(q) v_frd."""


@dataclass(frozen=True, eq=False)
class PointCloud:
    """The returns of one depth frame in local NED, with what the map needs to clear free space."""

    stamp_s: float
    points_ned_m: np.ndarray
    """(n, 3) float32 returns within the trusted depth range: the surfaces that were hit."""
    free_ends_ned_m: np.ndarray
    """(m, 3) float32 ends of rays that saw nothing within the range: free up to here, no surface."""
    sensor_origin_ned_m: np.ndarray
    """(3,) the camera's optical centre: every ray starts here."""
    frame_index: int = -1
