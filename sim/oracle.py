"""Ground-truth sensing: the local window read straight from the world (``--sensing oracle``)."""

from __future__ import annotations

import numpy as np

from planner.observation import ObservationConfig, window_origin
from sim.dynamics import VehicleState
from sim.world import World


class OracleSensing:
    """A map source that knows the world: the window is the true occupancy around the vehicle."""

    name = "oracle"

    def __init__(self, world: World, cfg: ObservationConfig):
        self.world = world
        self.cfg = cfg

    def reset(self) -> None:
        """Nothing to forget: ground truth has no memory."""

    def window(self, state: VehicleState, truth: VehicleState | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(o_map uint8, origin) for the window centred on the vehicle's estimate ``state``: the world's true
        occupancy in the world frame, so an estimate off the truth shifts the vehicle against it (``truth`` is
        not needed: ground truth is not seen from anywhere)."""
        origin = window_origin(state.pos_ned_m, self.cfg.shape, self.cfg.res_m)
        occ = self.world.occupancy(origin, self.cfg.shape, self.cfg.res_m)
        return occ.astype(np.uint8), origin
