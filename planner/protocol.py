"""The one interface every planner implements: the DT, each expert and the fallback."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from planner.observation import Observation
from planner.trajectory import Trajectory


@runtime_checkable
class Planner(Protocol):
    """A local replanner called at 2 Hz. ``plan`` returns None when it has no safe plan (the fallback acts)."""

    name: str

    def reset(self, goal_ned_m: np.ndarray) -> None:
        """Forget all state from the last flight; the next plans head for ``goal_ned_m``."""

    def plan(self, obs: Observation) -> Trajectory | None:
        """A trajectory starting at ``obs.stamp_s`` from the observation's reference state, or None."""
