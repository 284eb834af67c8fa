"""``config/onboard.yaml``: what the flight application (``flightstack run``) needs — the vehicle link, the mission,
the planner, the setpoint stream, the RC knob, the stages' rates, the watchdog and the geofence. Every key optional;
strict like every config (an unknown key or a value out of range names the file and the key)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from control.rc_knob import RCKnobConfig
from control.setpoints import SetpointConfig
from control.streamer import StreamerConfig
from core.config import CONFIG_DIR, ConfigError, from_dict, load, load_yaml
from perception.config import OnboardPerception
from planner.observation import ObservationConfig
from planner.registry import PLANNER_NAMES
from recorder.writer import RecorderConfig
from safety.fallback import FallbackConfig
from safety.gate import GateConfig
from safety.geofence import GeofenceConfig
from safety.watchdog import WatchdogConfig

RTG_SOURCES = ("param", "rc")


@dataclass(frozen=True)
class LinkConfig:
    url: str = "udpin://0.0.0.0:14540"
    """Where PX4 talks to the companion: PX4 SITL sends its onboard link to UDP 14540; on a Jetson wired to the
    flight controller's TELEM2, e.g. ``serial:///dev/ttyTHS1:921600``."""
    connect_timeout_s: float = field(default=10.0, metadata={"min": 0.5, "max": 600.0})
    ready_timeout_s: float = field(default=60.0, metadata={"min": 1.0, "max": 3600.0})
    """How long to wait for PX4 to report healthy, home set and a 3D fix before giving up."""
    telemetry_timeout_s: float = field(default=1.0, metadata={"min": 0.1, "max": 10.0})
    """Position telemetry older than this while flying is a lost link: hold, then failsafe."""
    gcs_system_ids: tuple[int, ...] = field(default=(255,), metadata={"min": 1, "max": 255})
    """MAVLink system ids whose operator commands (MAV_CMD_USER_1..3) the companion obeys (QGC's is 255); a
    command from any other system is acked DENIED and does nothing."""


@dataclass(frozen=True)
class MissionConfig:
    takeoff_alt_m: float = field(default=1.5, metadata={"min": 0.5, "max": 50.0})
    """Take-off and planning altitude above home (the planners fly level at it)."""
    goal_lat_deg: float | None = None
    """The goal (WGS84); None: the operator's START command brings it (param5 lat, param6 lon)."""
    goal_lon_deg: float | None = None
    goal_tolerance_m: float = field(default=0.5, metadata={"min": 0.1})
    time_limit_s: float = field(default=240.0, metadata={"min": 1.0})
    """Planning longer than this ends in hold (then landing, if ``land_at_goal``)."""
    autostart: bool = False
    """Start (arm, take off, plan) as soon as the vehicle is ready; False waits for the operator's START."""
    hold_s: float = field(default=2.0, metadata={"min": 0.0})
    """How long to hold at the goal before landing."""
    land_at_goal: bool = True
    exit_when_done: bool = True
    """After landing (or a failsafe), end the application; False waits for the next START."""
    stray_limit_m: float = field(default=1.0, metadata={"min": 0.1})
    """A vehicle this far from the reference has the next plan start from its own state."""


@dataclass(frozen=True)
class PlannerStageConfig:
    planner: str = "dt"
    model: str = "models/dt-default"
    """The DT model directory, relative to the repository (or absolute)."""
    planners_config: str = "config/planners.yaml"
    rate_hz: float = field(default=2.0, metadata={"min": 0.5, "max": 20.0})
    rtg: float | None = None
    """The RTG at boot (FS_RTG); None: the model card's default."""
    rtg_source: str = "param"
    """Where the RTG comes from at boot (FS_RTG_SRC): ``param`` (FS_RTG) or ``rc`` (the knob)."""
    speed_max_m_s: float = field(default=1.2, metadata={"min": 0.1, "max": 2.0})
    """FS_SPEED_MAX at boot: plans faster than this are withheld by the gate."""

    def __post_init__(self) -> None:
        if self.planner not in PLANNER_NAMES:
            raise ValueError(f"planner.planner: {self.planner!r} is none of {', '.join(PLANNER_NAMES)}")
        if self.rtg_source not in RTG_SOURCES:
            raise ValueError(f"planner.rtg_source: {self.rtg_source!r} is none of {', '.join(RTG_SOURCES)}")


@dataclass(frozen=True)
class CameraStageConfig:
    source: str = "realsense"
    """``realsense`` (a D455, or a recording with ``recording``); the simulator supplies its own."""
    recording: str | None = None
    rate_hz: float = field(default=6.0, metadata={"min": 1.0, "max": 90.0})
    """Frames integrated into the map per second (the rest are dropped)."""
    swept_radius_m: float = field(default=0.25, metadata={"min": 0.0, "max": 2.0})
    """Cells this close to the vehicle count as observed free at each frame (its body filled them)."""
    perception_config: str = "config/perception.yaml"
    """The perception chain's settings (its realsense, mount, pointcloud and voxel_map sections), shared with
    the simulated camera path so both build the same map."""


@dataclass(frozen=True)
class OnboardConfig:
    link: LinkConfig = field(default_factory=LinkConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    planner: PlannerStageConfig = field(default_factory=PlannerStageConfig)
    camera: CameraStageConfig = field(default_factory=CameraStageConfig)
    streamer: StreamerConfig = field(default_factory=StreamerConfig)
    setpoints: SetpointConfig = field(default_factory=SetpointConfig)
    rc: RCKnobConfig = field(default_factory=RCKnobConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    gate: GateConfig = field(default_factory=GateConfig)
    fallback: FallbackConfig = field(default_factory=FallbackConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    geofence: GeofenceConfig = field(default_factory=GeofenceConfig)
    recorder: RecorderConfig = field(default_factory=RecorderConfig)

    def __post_init__(self) -> None:
        g, alt = self.geofence, self.mission.takeoff_alt_m
        if not g.floor_m + g.margin_m <= alt <= g.ceiling_m - g.margin_m:
            raise ValueError(f"mission.takeoff_alt_m: {alt} m is outside the geofence's altitudes "
                             f"{g.floor_m + g.margin_m:g}..{g.ceiling_m - g.margin_m:g} m (floor/ceiling less margin)")


ONBOARD_YAML = CONFIG_DIR / "onboard.yaml"


def load_onboard_config(path: Path | str | None = None) -> OnboardConfig:
    try:
        return load(OnboardConfig, path or ONBOARD_YAML)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None


def load_onboard_perception(path: Path | str) -> OnboardPerception:
    path = Path(path)
    data = load_yaml(path)
    keep = {f: data[f] for f in ("realsense", "mount", "pointcloud", "voxel_map") if f in data}
    return from_dict(OnboardPerception, keep, path.name)


def repo_path(text: str) -> Path:
    """A path from the config: absolute as it is, else relative to the repository."""
    p = Path(text)
    return p if p.is_absolute() else CONFIG_DIR.parent / p
