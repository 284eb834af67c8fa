"""Every planner by the name the command line and ``config/onboard.yaml`` know it by, and how each is built
(onboard: the flight application builds its planner here, the offline tools through ``learning.planners``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from core.config import CONFIG_DIR, load
from planner.dt.runtime import DTRuntimeConfig
from planner.experts.ego import SAFE_EGO_CONFIG, EgoConfig, EgoPlanner
from planner.experts.medial import MedialConfig, MedialPlanner
from planner.experts.vigo import VigoConfig, VigoPlanner
from planner.observation import Observation
from planner.protocol import Planner
from planner.straight import StraightConfig, StraightPlanner
from planner.trajectory import Trajectory

EXPERT_NAMES = ("medial", "ego", "safe-ego", "vigo")
BASELINE_NAMES = ("straight",)
"""Non-learned planners that are no expert: no training data is collected from them."""
PLANNER_NAMES = (*EXPERT_NAMES, *BASELINE_NAMES, "dt")
DEFAULT_MODEL = Path(__file__).resolve().parent.parent / "models" / "dt-default"

Check = Callable[[Trajectory, Observation], "str | None"]
"""The safety gate's check (``safety.gate.Gate.check``): why a plan may not fly, or None."""


@dataclass(frozen=True)
class PlannersConfig:
    medial: MedialConfig = field(default_factory=MedialConfig)
    ego: EgoConfig = field(default_factory=EgoConfig)
    safe_ego: EgoConfig = SAFE_EGO_CONFIG
    vigo: VigoConfig = field(default_factory=VigoConfig)
    straight: StraightConfig = field(default_factory=StraightConfig)
    dt: DTRuntimeConfig = field(default_factory=DTRuntimeConfig)


def load_planners_config(path: Path | str | None = None) -> PlannersConfig:
    return load(PlannersConfig, path or CONFIG_DIR / "planners.yaml")


def make_planner(name: str, cfg: PlannersConfig, model_dir: Path | str | None = None,
                 rtg: float | None = None, check: Check | None = None) -> Planner:
    """A fresh planner by name; ``dt`` loads ``model_dir`` (default: the shipped model) and asks ``check`` (the
    gate the loop that flies it will ask) of every plan it considers."""
    if name == "dt":
        from planner.dt.policy import DTPlanner

        return DTPlanner(model_dir or DEFAULT_MODEL, rtg=rtg, cfg=cfg.dt, check=check)
    if name == "straight":
        return StraightPlanner(cfg.straight)
    if name == "medial":
        return MedialPlanner(cfg.medial)
    if name == "ego":
        return EgoPlanner(cfg.ego, name="ego")
    if name == "safe-ego":
        return EgoPlanner(cfg.safe_ego, name="safe-ego")
    if name == "vigo":
        return VigoPlanner(cfg.vigo)
    raise ValueError(f"unknown planner {name!r} (choose from {', '.join(PLANNER_NAMES)})")
