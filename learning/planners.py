"""Planner and sensing names as the command line knows them, and how each is built."""

from __future__ import annotations

from pathlib import Path

from planner import registry
from planner.observation import ObservationConfig
from planner.protocol import Planner
from planner.registry import (  # noqa: F401 (the names the offline tools import from here)
    BASELINE_NAMES,
    DEFAULT_MODEL,
    EXPERT_NAMES,
    PLANNER_NAMES,
    PlannersConfig,
    load_planners_config,
)
from safety.gate import Gate
from sim.rollout import MapSource
from sim.world import World

SENSING_NAMES = ("oracle", "camera")


def make_planner(name: str, cfg: PlannersConfig, model_dir: Path | str | None = None,
                 rtg: float | None = None, gate: Gate | None = None) -> Planner:
    """A fresh planner by command-line name (:func:`planner.registry.make_planner`); ``dt`` asks ``gate``
    (default: the gate's defaults) of every plan it considers, as the loop that flies it will."""
    return registry.make_planner(name, cfg, model_dir, rtg, (gate or Gate()).check if name == "dt" else None)


def make_sensing(name: str, world: World, obs_cfg: ObservationConfig, seed: int = 0) -> MapSource:
    """The map source by command-line name: ground truth, or the simulated D455 and the rolling map."""
    if name == "oracle":
        from sim.oracle import OracleSensing

        return OracleSensing(world, obs_cfg)
    if name == "camera":
        from learning.settings import load_perception_config
        from sim.camera_sensing import CameraSensing

        pcfg = load_perception_config()
        return CameraSensing(world, obs_cfg, pcfg.camera_sensing_config(), pcfg.voxel_map, seed=seed)
    raise ValueError(f"unknown sensing {name!r} (choose from {', '.join(SENSING_NAMES)})")
