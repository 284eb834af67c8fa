"""The onboard perception chain's settings: the onboard sections of ``config/perception.yaml`` (the simulated
camera's sections extend them in ``learning.settings.PerceptionConfig``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from perception.frames import CameraMount
from perception.pointcloud import PointCloudConfig
from perception.realsense import RealSenseConfig
from perception.voxelmap import VoxelMapConfig


@dataclass(frozen=True)
class OnboardPerception:
    realsense: RealSenseConfig = field(default_factory=RealSenseConfig)
    mount: CameraMount = field(default_factory=CameraMount)
    pointcloud: PointCloudConfig = field(default_factory=PointCloudConfig)
    voxel_map: VoxelMapConfig = field(default_factory=VoxelMapConfig)
