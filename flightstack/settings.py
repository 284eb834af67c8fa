"""The project's configuration files, loaded into the components' typed dataclasses.

``config/sim.yaml`` holds the hardware-free world (worlds, dynamics, episode rules, observation window);
``config/planners.yaml`` holds the expert planners' parameters. Both only override defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from flightstack.config import CONFIG_DIR, load
from planner.observation import ObservationConfig
from planner.rollout import EpisodeConfig
from sim.dynamics import DynamicsConfig
from sim.worlds import WorldsConfig


@dataclass(frozen=True)
class SimConfig:
    worlds: WorldsConfig = field(default_factory=WorldsConfig)
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)


def load_sim_config(path: Path | str | None = None) -> SimConfig:
    return load(SimConfig, path or CONFIG_DIR / "sim.yaml")
