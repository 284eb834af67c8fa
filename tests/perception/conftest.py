"""Synthetic depth frames shared by the perception tests."""

import math

import numpy as np
import pytest

from perception.types import CameraIntrinsics, DepthFrame


@pytest.fixture
def d455() -> CameraIntrinsics:
    """D455-like intrinsics at 848 × 480 (87° × 58°)."""
    return CameraIntrinsics.from_fov(848, 480, math.radians(87.0), math.radians(58.0))


@pytest.fixture
def wall_frame(d455):
    """``make(depth_m, stamp_s=0.0, index=0)``: a frame of a flat wall facing the camera at ``depth_m`` (optical
    z). ``depth_m`` may also be an (H, W) array in metres (0 = no data)."""

    def make(depth_m, stamp_s: float = 0.0, index: int = 0) -> DepthFrame:
        z = np.broadcast_to(np.asarray(depth_m, dtype=float), (d455.height, d455.width))
        return DepthFrame(stamp_s, np.rint(z * 1000.0).astype(np.uint16), 0.001, d455, index, "test")

    return make
