"""Ground-truth sensing: the local window read straight from the world (``--sensing oracle``)."""

from __future__ import annotations

import numpy as np

from planner.observation import ObservationConfig, window_origin
from sim.dynamics import VehicleState
from sim.world import World


class OracleSensing:
    """A map source that knows the world: the window is the true occupancy around the vehicle, registered at the
    vehicle's estimate as every onboard map is (perfect perception, not a perfect prior map)."""

    name = "oracle"

    def __init__(self, world: World, cfg: ObservationConfig):
        self.world = world
        self.cfg = cfg

    def reset(self) -> None:
        """Nothing to forget: ground truth has no memory."""

    def window(self, state: VehicleState, truth: VehicleState | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(o_map uint8, origin) for the window centred on the vehicle's estimate ``state``: the world's true
        occupancy about the ``truth`` (None: the estimate is the truth), shifted by the estimate's offset from it.
        The obstacles stand where they are relative to the vehicle, as a D455 registered at the estimate would put
        them; a world-frame map would be a prior map the vehicle cannot localize in (docs/decisions.md D70)."""
        origin = window_origin(state.pos_ned_m, self.cfg.shape, self.cfg.res_m)
        offset = np.zeros(3) if truth is None else np.asarray(state.pos_ned_m) - np.asarray(truth.pos_ned_m)
        occ = self.world.occupancy(origin - offset, self.cfg.shape, self.cfg.res_m)
        return occ.astype(np.uint8), origin
