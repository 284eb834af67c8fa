"""The project's configuration files, loaded into the components' typed dataclasses.

``config/sim.yaml`` holds the hardware-free world (worlds, dynamics, episode rules, observation window);
``config/planners.yaml`` holds the expert planners' parameters. Both only override defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from core.config import CONFIG_DIR, load
from perception.config import OnboardPerception
from planner.observation import ObservationConfig
from sim.camera import SimCameraConfig
from sim.camera_sensing import CameraSensingConfig
from sim.dynamics import DynamicsConfig
from sim.rollout import EpisodeConfig
from sim.worlds import WorldsConfig


@dataclass(frozen=True)
class SimConfig:
    worlds: WorldsConfig = field(default_factory=WorldsConfig)
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)


def load_sim_config(path: Path | str | None = None) -> SimConfig:
    return load(SimConfig, path or CONFIG_DIR / "sim.yaml")


@dataclass(frozen=True)
class CameraSensingOptions:
    """The ``camera_sensing`` section: only what is not shared with the other sections."""

    frames_per_window: int = field(default=3, metadata={"min": 1, "max": 30})
    swept_radius_m: float = field(default=0.25, metadata={"min": 0.0, "max": 2.0})


@dataclass(frozen=True)
class PerceptionConfig(OnboardPerception):
    """``config/perception.yaml``: the onboard perception chain (its sections: ``OnboardPerception``) and the
    simulated camera that can feed it."""

    sim_camera: SimCameraConfig = field(default_factory=SimCameraConfig)
    camera_sensing: CameraSensingOptions = field(default_factory=CameraSensingOptions)

    def camera_sensing_config(self) -> CameraSensingConfig:
        """The sim camera path assembled from the shared sections (one mount, one point cloud config)."""
        return CameraSensingConfig(frames_per_window=self.camera_sensing.frames_per_window, camera=self.sim_camera,
                                   mount=self.mount, pointcloud=self.pointcloud,
                                   swept_radius_m=self.camera_sensing.swept_radius_m)


def load_perception_config(path: Path | str | None = None) -> PerceptionConfig:
    return load(PerceptionConfig, path or CONFIG_DIR / "perception.yaml")
