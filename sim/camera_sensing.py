"""Camera sensing for closed-loop rollouts (``--sensing camera``): the onboard perception path, fed by the sim.

sim camera → ``perception.pointcloud`` → ``perception.voxelmap`` → the planner's local window, with the same
``MapSource`` interface as :class:`sim.oracle.OracleSensing`. The planners then know only what the camera has
seen. The rollout asks for a window at the plan rate (2 Hz); between two calls the camera takes
``frames_per_window`` frames, at poses interpolated (through ``PoseHistory``, as onboard) between the vehicle
states of the two calls; the last frame is taken at the current state. See docs/perception.md for the choice.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from perception.frames import CameraMount
from perception.pointcloud import DepthToCloud, PointCloudConfig, PoseHistory
from perception.types import PointCloud, Pose
from perception.voxelmap import RollingVoxelMap, VoxelMapConfig
from planner.observation import ObservationConfig
from sim.camera import SimCameraConfig, SimDepthCamera, pose_from_state
from sim.dynamics import VehicleState
from sim.world import World


@dataclass(frozen=True)
class CameraSensingConfig:
    frames_per_window: int = field(default=3, metadata={"min": 1, "max": 30})
    """Camera frames integrated per window call (3 at a 2 Hz plan rate = a 6 fps camera)."""
    camera: SimCameraConfig = field(default_factory=SimCameraConfig)
    mount: CameraMount = field(default_factory=CameraMount)
    pointcloud: PointCloudConfig = field(default_factory=PointCloudConfig)
    swept_radius_m: float = field(default=0.25, metadata={"min": 0.0, "max": 2.0})
    """At each frame the cells within this of the vehicle count as observed (``RollingVoxelMap.mark_known``):
    the vehicle's body filled them, so nothing stands there (the episode's vehicle radius)."""


class CameraSensing:
    """A map source that sees the world only through the simulated D455 and the rolling voxel map."""

    name = "camera"

    def __init__(self, world: World, obs_cfg: ObservationConfig, cfg: CameraSensingConfig | None = None,
                 map_cfg: VoxelMapConfig | None = None, seed: int = 0):
        self.world = world
        self.obs_cfg = obs_cfg
        self.cfg = cfg or CameraSensingConfig()
        self.map_cfg = map_cfg or VoxelMapConfig(shape=tuple(obs_cfg.shape), res_m=obs_cfg.res_m)
        if abs(self.map_cfg.res_m - obs_cfg.res_m) > 1e-9:
            raise ValueError(f"voxel map resolution {self.map_cfg.res_m} m differs from the observation's "
                             f"{obs_cfg.res_m} m")
        self.camera = SimDepthCamera(world, self.cfg.camera, self.cfg.mount, seed=seed)
        self.to_cloud = DepthToCloud(self.cfg.pointcloud, self.cfg.mount)
        self.map = RollingVoxelMap(self.map_cfg)
        self.history = PoseHistory(span_s=5.0)
        """The estimated poses: what each frame's cloud is registered with, as onboard."""
        self.true_history = PoseHistory(span_s=5.0)
        """The true poses: where the camera takes each frame from."""
        self._last_stamp: float | None = None
        self.last_known: np.ndarray | None = None
        """Which cells of the last window the camera has observed (``RollingVoxelMap.known_window``)."""
        self.last_struck: np.ndarray | None = None
        """Which cells of the last window have held a return (``RollingVoxelMap.struck_window``)."""

    def reset(self) -> None:
        """Forget the map and the poses: a new flight starts blind."""
        self.camera.reset()
        self.map.reset()
        self.history.clear()
        self.true_history.clear()
        self._last_stamp = None
        self.last_known = None
        self.last_struck = None

    def window(self, state: VehicleState, truth: VehicleState | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(o_map uint8, origin) of the window centred on the vehicle's estimate ``state``, from what the camera
        has seen so far: frames taken from the ``truth`` (None: the estimate is the truth), registered at the
        estimate, so the estimator's wander shifts what the map holds as it does onboard."""
        now = float(state.stamp_s)
        truth = state if truth is None else truth
        self.history.push(pose_from_state(now, state.pos_ned_m, state.yaw_rad))
        self.true_history.push(pose_from_state(now, truth.pos_ned_m, truth.yaw_rad))
        if self._last_stamp is None or now <= self._last_stamp:
            stamps = [now]
        else:
            n = self.cfg.frames_per_window
            stamps = [self._last_stamp + (now - self._last_stamp) * (k + 1) / n for k in range(n)]
        for stamp in stamps:
            pose, seen_from = self.history.at(stamp), self.true_history.at(stamp)
            if pose is None or seen_from is None:  # cannot happen: the stamps lie between two pushed states
                continue
            self.map.move_to(pose.pos_ned_m)
            self.map.integrate(self._cloud(seen_from, pose))
            self.map.mark_known(pose.pos_ned_m, self.cfg.swept_radius_m)
        self._last_stamp = now
        self.map.move_to(state.pos_ned_m)
        shape = tuple(self.obs_cfg.shape)
        self.last_known = self.map.known_window(state.pos_ned_m, shape, self.obs_cfg.res_m)
        self.last_struck = self.map.struck_window(state.pos_ned_m, shape, self.obs_cfg.res_m)
        return self.map.window(state.pos_ned_m, shape, self.obs_cfg.res_m)

    def _cloud(self, seen_from: Pose, pose: Pose) -> PointCloud:
        """The point cloud of the frame the camera takes at ``seen_from``, registered at ``pose``. Where the cloud
        stage strides by the camera's render step, it reads exactly the rendered pixels, so those go to it
        directly: building the full-resolution frame only to stride through it again gives the same cloud."""
        cam, cloud = self.camera, self.to_cloud
        if cam.cfg.render_step_px == cloud.cfg.stride_px and cloud.cfg.backend == "numpy":
            units = cam.render_units(seen_from)
            return cloud.from_sampled(units, cam.cfg.depth_unit_m, cam.intrinsics, float(pose.stamp_s), pose,
                                      cam.last_frame_index)
        return cloud(cam.render(seen_from), pose)
