"""Planner and sensing names as the command line knows them, and how each is built."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from planner.experts.vigo import VigoConfig, VigoPlanner

from flightstack.config import CONFIG_DIR, load
from planner.experts.ego import SAFE_EGO_CONFIG, EgoConfig, EgoPlanner
from planner.experts.medial import MedialConfig, MedialPlanner
from planner.observation import ObservationConfig
from planner.protocol import Planner
from planner.rollout import MapSource
from sim.world import World

EXPERT_NAMES = ("medial", "ego", "safe-ego", "vigo")
SENSING_NAMES = ("oracle", "camera")


@dataclass(frozen=True)
class PlannersConfig:
    medial: MedialConfig = field(default_factory=MedialConfig)
    ego: EgoConfig = field(default_factory=EgoConfig)
    safe_ego: EgoConfig = SAFE_EGO_CONFIG
    vigo: VigoConfig = field(default_factory=VigoConfig)


def load_planners_config(path: Path | str | None = None) -> PlannersConfig:
    return load(PlannersConfig, path or CONFIG_DIR / "planners.yaml")


def make_planner(name: str, cfg: PlannersConfig) -> Planner:
    """A fresh planner by command-line name."""
    if name == "medial":
        return MedialPlanner(cfg.medial)
    if name == "ego":
        return EgoPlanner(cfg.ego, name="ego")
    if name == "safe-ego":
        return EgoPlanner(cfg.safe_ego, name="safe-ego")
    if name == "vigo":
        return VigoPlanner(cfg.vigo)
    raise ValueError(f"unknown planner {name!r} (choose from {', '.join(EXPERT_NAMES)})")


def make_sensing(name: str, world: World, obs_cfg: ObservationConfig, seed: int = 0) -> MapSource:
    """The map source by command-line name: ground truth, or the simulated D455 and the rolling map."""
    if name == "oracle":
        from sim.oracle import OracleSensing

        return OracleSensing(world, obs_cfg)
    if name == "camera":
        from sim.camera_sensing import CameraSensing

        return CameraSensing(world, obs_cfg, seed=seed)
    raise ValueError(f"unknown sensing {name!r} (choose from {', '.join(SENSING_NAMES)})")
