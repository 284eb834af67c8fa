"""`flightstack collect`: expert flights in generated worlds, recorded step by step as DT training data.

Trajectory j flies in world w = j // per_world (a new world every ``per_world`` trajectories, as in the paper),
world w of suite ``suites[w % len(suites)]`` with seed ``seed + w``; its expert is ``experts[j % len(experts)]`` and
its start and goal are drawn per trajectory (either direction along the world). Everything about trajectory j is a
function of (j, settings), so collection is resumable and any process — local or on a Ray cluster — can fly it.

The action of step t is the tail a3..a5 of the quintic that starts at the step's reference state (a0..a2) and
best fits, in least squares, the reference the vehicle was then actually commanded over the next horizon: the
expert's successive plans, each followed until the next one replaced it. That is "what the expert flew", in the
same terms the DT's own output will be flown.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planner import quintic
from planner.observation import Observation
from planner.trajectory import Trajectory


@dataclass(frozen=True)
class CollectConfig:
    per_world: int = field(default=10, metadata={"min": 1})
    """Trajectories flown in one world before the next world (the paper: 100)."""
    experts: tuple[str, ...] = ("medial", "ego", "vigo")
    horizon_s: float = field(default=2.0, metadata={"min": 0.5, "max": 10.0})
    """Horizon of the action quintic (the seed authors' 2.0 s)."""
    fit_samples: int = field(default=20, metadata={"min": 4})
    lateral_spread_m: float = field(default=8.0, metadata={"min": 0.0})
    """Start and goal are each drawn within ± this of the world's centre line."""
    endpoint_clearance_m: float = field(default=1.0, metadata={"min": 0.3})
    flip_probability: float = field(default=0.5, metadata={"min": 0.0, "max": 1.0})
    """Chance that a trajectory flies the world in the other direction (goal side to start side)."""
    styles: bool = True
    """Draw each trajectory's safety style: the expert's margin parameter, uniformly within the ranges below,
    so that the same situations appear flown wide and close (what the RTG can then select)."""
    medial_inflation_m: tuple[float, float] = field(default=(0.5, 1.2), metadata={"min": 0.1})
    ego_clearance_m: tuple[float, float] = field(default=(0.3, 1.0), metadata={"min": 0.05})
    vigo_d_thresh_m: tuple[float, float] = field(default=(0.35, 1.0), metadata={"min": 0.05})


@dataclass(frozen=True)
class TrajectoryJob:
    index: int
    suite: str
    world_seed: int
    expert: str
    sensing: str

    @property
    def name(self) -> str:
        return f"{self.index:06d}-{self.suite}-{self.world_seed}-{self.expert}"


def plan_jobs(n: int, suites: list[str], seed: int, sensing: str, cfg: CollectConfig) -> list[TrajectoryJob]:
    jobs = []
    for j in range(n):
        w = j // cfg.per_world
        jobs.append(TrajectoryJob(j, suites[w % len(suites)], seed + w, cfg.experts[j % len(cfg.experts)], sensing))
    return jobs


STYLE_FIELDS = {"medial": ("medial", "inflation_m", "medial_inflation_m"),
                "ego": ("ego", "clearance_m", "ego_clearance_m"),
                "safe-ego": ("safe_ego", "clearance_m", "ego_clearance_m"),
                "vigo": ("vigo", "d_thresh_m", "vigo_d_thresh_m")}
"""expert → (its section in the planners config, the margin field, the range field of CollectConfig)."""


def draw_style(job: TrajectoryJob, cfg: CollectConfig) -> dict[str, float]:
    """The trajectory's style: ``{"style": s in [0, 1], <margin field>: value}``; empty when styles are off."""
    if not cfg.styles or job.expert not in STYLE_FIELDS:
        return {}
    _, name, range_field = STYLE_FIELDS[job.expert]
    lo, hi = getattr(cfg, range_field)
    s = float(np.random.default_rng([job.world_seed, job.index, 13]).random())
    return {"style": round(s, 4), name: round(lo + s * (hi - lo), 4)}


def styled(planners_cfg: Any, expert: str, style: dict[str, float]) -> Any:
    """The planners config with the expert's margin set to the style's value."""
    if not style:
        return planners_cfg
    section, name, _ = STYLE_FIELDS[expert]
    sub = dataclasses.replace(getattr(planners_cfg, section), **{name: style[name]})
    return dataclasses.replace(planners_cfg, **{section: sub})


def draw_endpoints(world: Any, job: TrajectoryJob, cfg: CollectConfig, layout: Any) -> tuple[np.ndarray, np.ndarray]:
    """Start and goal on opposite sides of the world, both clear of obstacles."""
    rng = np.random.default_rng([job.world_seed, job.index, 11])
    cy, z = layout.width_m / 2.0, -layout.altitude_m
    xs = (layout.start_margin_m, layout.length_m - layout.start_margin_m)
    pts = []
    for x in xs:
        for _ in range(100):
            p = np.array([x + rng.uniform(-1.0, 1.0), cy + rng.uniform(-cfg.lateral_spread_m, cfg.lateral_spread_m), z])
            if world.distance(p[None])[0] >= cfg.endpoint_clearance_m:
                break
        pts.append(p)
    start, goal = pts
    if rng.random() < cfg.flip_probability:
        start, goal = goal, start
    return start, goal


def executed_reference(plans: list[Trajectory], t_s: np.ndarray) -> np.ndarray:
    """Positions (n, 3) the vehicle was commanded at ``t_s``: each plan holds until the next one starts."""
    stamps = np.array([p.stamp_s for p in plans])
    idx = np.clip(np.searchsorted(stamps, t_s, side="right") - 1, 0, len(plans) - 1)
    out = np.empty((len(t_s), 3))
    for i in np.unique(idx):
        m = idx == i
        out[m] = plans[i].sample(t_s[m])
    return out


def fit_plan_actions(steps: list[Observation], own: list[Trajectory | None], executed: np.ndarray,
                     cfg: CollectConfig) -> np.ndarray:
    """(T, 9) a3..a5 fitted to the plan the expert made at each step, over the horizon: a function of what the
    expert saw then, unlike the executed reference, which also holds its next replans. Where it made no plan
    (the fallback flew) the executed fit ``executed`` stands in."""
    taus = np.linspace(cfg.horizon_s / cfg.fit_samples, cfg.horizon_s, cfg.fit_samples)
    actions = np.array(executed, dtype=float, copy=True)
    for i, (obs, plan) in enumerate(zip(steps, own)):
        if plan is None:
            continue
        head = quintic.head_from_state(obs.pos_ned_m, obs.vel_ned_m_s, obs.acc_ned_m_s2)
        actions[i] = quintic.fit_tail(head, taus, plan.sample(obs.stamp_s + taus)).reshape(-1)
    return actions


def fit_actions(steps: list[Observation], plans: list[Trajectory], cfg: CollectConfig) -> np.ndarray:
    """(T, 9) action per step: a3..a5 fitted to the executed reference over the horizon."""
    taus = np.linspace(cfg.horizon_s / cfg.fit_samples, cfg.horizon_s, cfg.fit_samples)
    actions = np.empty((len(steps), 9))
    for i, obs in enumerate(steps):
        head = quintic.head_from_state(obs.pos_ned_m, obs.vel_ned_m_s, obs.acc_ned_m_s2)
        tail = quintic.fit_tail(head, taus, executed_reference(plans, obs.stamp_s + taus))
        actions[i] = tail.reshape(-1)
    return actions
