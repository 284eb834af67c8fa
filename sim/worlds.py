"""Seeded world generators, after the seed paper: grid worlds and random worlds.

Both put the start and the goal on opposite sides of an obstacle field (x is the long axis), about 30 m apart,
each inside a clear disc. The same (suite, seed, config) always gives the same world.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

import numpy as np

from sim.world import World, WorldSpec, box, cylinder

SUITES = ("grid", "random")


@dataclass(frozen=True)
class LayoutConfig:
    """Where start and goal go (shared by both generators)."""

    length_m: float = field(default=40.0, metadata={"min": 10.0})
    """World extent along x; start near x = margin, goal near x = length - margin."""
    width_m: float = field(default=30.0, metadata={"min": 10.0})
    """World extent along y (the obstacle field's width)."""
    start_margin_m: float = field(default=5.0, metadata={"min": 1.0})
    lateral_spread_m: float = field(default=5.0, metadata={"min": 0.0})
    """Start and goal are each offset by U(-spread, spread) from the centre line (flights of ~30-32 m)."""
    clear_radius_m: float = field(default=1.5, metadata={"min": 0.5})
    """No obstacle comes within this distance of the start or the goal."""
    altitude_m: float = field(default=1.5, metadata={"min": 0.5})
    """Flight altitude above ground; start and goal are at z = -altitude (NED)."""
    obstacle_height_m: tuple[float, float] = field(default=(3.0, 6.0), metadata={"min": 0.1})


@dataclass(frozen=True)
class GridWorldConfig:
    """Pillars on a regular grid; one spacing per world (the paper: 2-4 m)."""

    spacing_m: tuple[float, float] = field(default=(2.0, 4.0), metadata={"min": 0.5})
    pillar_radius_m: tuple[float, float] = field(default=(0.25, 0.4), metadata={"min": 0.05})
    """Pillar footprint radius range, one value per world; square pillars get this half-size."""
    square_fraction: float = field(default=0.5, metadata={"min": 0.0, "max": 1.0})
    """Probability that a world's pillars are square boxes instead of cylinders."""
    field_start_m: float = field(default=8.0, metadata={"min": 0.0})
    """The grid covers x in [field_start, length - field_start]."""


@dataclass(frozen=True)
class RandomWorldConfig:
    """Obstacles of varied size and shape scattered over the field (the paper: 300-400 of them)."""

    count: tuple[int, int] = field(default=(300, 400), metadata={"min": 0})
    cylinder_radius_m: tuple[float, float] = field(default=(0.15, 0.45), metadata={"min": 0.05})
    box_half_size_m: tuple[float, float] = field(default=(0.15, 0.6), metadata={"min": 0.05})
    box_fraction: float = field(default=0.4, metadata={"min": 0.0, "max": 1.0})
    min_gap_m: float = field(default=0.7, metadata={"min": 0.0})
    """Minimum gap between the bounding circles of two obstacles, so that the field stays passable."""
    field_margin_m: float = field(default=5.0, metadata={"min": -50.0})
    """The field extends this far beyond the world's width on each side (obstacles off the corridor)."""


@dataclass(frozen=True)
class WorldsConfig:
    layout: LayoutConfig = field(default_factory=LayoutConfig)
    grid: GridWorldConfig = field(default_factory=GridWorldConfig)
    random: RandomWorldConfig = field(default_factory=RandomWorldConfig)


def _plain(cfg: WorldsConfig) -> dict:
    """The config as JSON-native data (lists, not tuples), so a spec equals its JSON round trip."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def _start_goal(rng: np.random.Generator, lay: LayoutConfig) -> tuple[np.ndarray, np.ndarray]:
    cy = lay.width_m / 2.0
    z = -lay.altitude_m
    sy = cy + rng.uniform(-lay.lateral_spread_m, lay.lateral_spread_m)
    gy = cy + rng.uniform(-lay.lateral_spread_m, lay.lateral_spread_m)
    start = np.array([lay.start_margin_m, sy, z])
    goal = np.array([lay.length_m - lay.start_margin_m, gy, z])
    return start, goal


def _clear(obstacles: list[dict], points: list[np.ndarray], radius_m: float) -> list[dict]:
    """Drop obstacles whose surface comes within ``radius_m`` of any point."""
    if not obstacles:
        return obstacles
    spec = WorldSpec("tmp", 0, {}, (0, 0, 0), (0, 0, 0), ((0, 0), (0, 0)), tuple(obstacles))
    d = World(spec).signed_distances(np.array(points))
    keep = (d >= radius_m).all(axis=0)
    return [o for o, k in zip(obstacles, keep) if k]


def grid_world(seed: int, cfg: WorldsConfig) -> WorldSpec:
    rng = np.random.default_rng([seed, 1])
    lay, g = cfg.layout, cfg.grid
    start, goal = _start_goal(rng, lay)
    spacing = float(rng.uniform(*g.spacing_m))
    radius = float(rng.uniform(*g.pillar_radius_m))
    square = bool(rng.random() < g.square_fraction)
    x0 = g.field_start_m + rng.uniform(0.0, spacing)
    y0 = rng.uniform(0.0, spacing)
    obstacles = []
    for x in np.arange(x0, lay.length_m - g.field_start_m + 1e-9, spacing):
        for y in np.arange(y0 - spacing, lay.width_m + spacing, spacing):
            h = float(rng.uniform(*lay.obstacle_height_m))
            if square:
                obstacles.append(box((x, y), (radius, radius), 0.0, h))
            else:
                obstacles.append(cylinder((x, y), radius, h))
    obstacles = _clear(obstacles, [start, goal], lay.clear_radius_m)
    params = {"spacing_m": spacing, "pillar_radius_m": radius, "square": square,
              "config": _plain(cfg)}
    return WorldSpec("grid", int(seed), params, tuple(start), tuple(goal),
                     ((0.0, lay.length_m), (0.0, lay.width_m)), tuple(obstacles))


def random_world(seed: int, cfg: WorldsConfig) -> WorldSpec:
    rng = np.random.default_rng([seed, 2])
    lay, rc = cfg.layout, cfg.random
    start, goal = _start_goal(rng, lay)
    n_target = int(rng.integers(rc.count[0], rc.count[1] + 1))
    x_lo, x_hi = 0.0, lay.length_m
    y_lo, y_hi = -rc.field_margin_m, lay.width_m + rc.field_margin_m
    centers = np.zeros((0, 2))
    bounds = np.zeros(0)
    obstacles: list[dict] = []
    attempts = 0
    # Rejection sampling keeps a minimum gap between obstacles; the attempt cap keeps it bounded even when the
    # config asks for more obstacles than fit (then the world simply has fewer, recorded in params).
    while len(obstacles) < n_target and attempts < 50 * max(n_target, 1):
        attempts += 1
        c = np.array([rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi)])
        h = float(rng.uniform(*lay.obstacle_height_m))
        if rng.random() < rc.box_fraction:
            half = rng.uniform(*rc.box_half_size_m, size=2)
            ob = box(tuple(c), tuple(half), float(rng.uniform(0, np.pi)), h)
            br = float(np.hypot(*half))
        else:
            r = float(rng.uniform(*rc.cylinder_radius_m))
            ob = cylinder(tuple(c), r, h)
            br = r
        if len(centers) and np.any(np.hypot(*(centers - c).T) < bounds + br + rc.min_gap_m):
            continue
        if min(np.hypot(*(c - start[:2])), np.hypot(*(c - goal[:2]))) < br + lay.clear_radius_m:
            continue
        obstacles.append(ob)
        centers = np.vstack([centers, c])
        bounds = np.append(bounds, br)
    params = {"count_target": n_target, "count": len(obstacles), "config": _plain(cfg)}
    return WorldSpec("random", int(seed), params, tuple(start), tuple(goal),
                     ((x_lo, x_hi), (y_lo, y_hi)), tuple(obstacles))


def make_world(suite: str, seed: int, cfg: WorldsConfig | None = None) -> WorldSpec:
    """The world of ``suite`` ('grid' or 'random') for ``seed``."""
    cfg = cfg or WorldsConfig()
    if suite == "grid":
        return grid_world(seed, cfg)
    if suite == "random":
        return random_world(seed, cfg)
    raise ValueError(f"unknown suite {suite!r} (expected one of: {', '.join(SUITES)})")
