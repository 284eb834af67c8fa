"""Small hand-made scenes and ground-truth observations, for tests and quick experiments."""

from __future__ import annotations

import numpy as np

from planner.observation import Observation, ObservationConfig, build_observation, window_origin
from sim.world import World, WorldSpec


def scene(obstacles: list[dict], start=(10.0, 10.0, -1.5), goal=(30.0, 10.0, -1.5),
          bounds=((0.0, 40.0), (0.0, 20.0))) -> World:
    """A world made of the given obstacles (see :func:`sim.world.cylinder` and :func:`sim.world.box`)."""
    return World(WorldSpec("scene", 0, {}, tuple(map(float, start)), tuple(map(float, goal)), bounds,
                           tuple(obstacles)))


def observe(world: World, pos, vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0), stamp_s: float = 3.0,
            cfg: ObservationConfig | None = None) -> Observation:
    """The observation a planner gets at ``pos`` (as the reference state) with the true local window."""
    cfg = cfg or ObservationConfig()
    origin = window_origin(np.asarray(pos, float), cfg.shape, cfg.res_m)
    o_map = world.occupancy(origin, cfg.shape, cfg.res_m).astype(np.uint8)
    return build_observation(stamp_s, o_map, origin, np.asarray(pos, float), np.asarray(vel, float),
                             np.asarray(acc, float), world.goal, cfg)
