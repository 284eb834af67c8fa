"""What flies after each plan step, onboard and in the simulated loop alike: the planner's plan if the gate lets
it, else the fallback (keep the last plan, or brake)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner.localgrid import LocalGrid
from planner.observation import Observation
from planner.protocol import PlanResult
from planner.trajectory import Trajectory
from safety.fallback import FallbackConfig, fallback
from safety.gate import Gate


@dataclass(frozen=True)
class Decision:
    flown: Trajectory
    """What the vehicle flies from now on."""
    new: Trajectory | None
    """The planner's plan, where it flies (None: the fallback flies)."""
    withheld: Trajectory | None
    """A plan that did not fly: the gate refused it, or the planner withheld it."""
    reason: str | None
    """Why no new plan flies: the gate's reason, or the planner's."""
    gated: bool
    """The gate refused the planner's plan."""
    fallback: str | None
    """'keep', 'brake' or 'back_off' (a hold moved clear, :func:`safety.fallback.back_off`) where the fallback
    flies."""


def decide(result: PlanResult, obs: Observation, gate: Gate, current: Trajectory, stop: FallbackConfig) -> Decision:
    """Gate the planner's result; where nothing may fly, the fallback of ``current`` (the plan being flown)."""
    new = result.trajectory
    gated = None if new is None else gate.check(new, obs)
    withheld = result.withheld
    if gated is not None:  # nothing flies that the gate refused, whichever planner made it
        withheld, new = new, None
    reason = gated if gated is not None else result.reason
    if new is not None:
        return Decision(new, new, withheld, reason, False, None)
    kept = fallback(current, obs.stamp_s, stop, map_clearance(obs))
    kind = "keep" if kept is current else "back_off" if kept.planner == "hold" else "brake"
    return Decision(kept, None, withheld, reason, gated is not None, kind)


def map_clearance(obs: Observation) -> Callable[[np.ndarray], np.ndarray]:
    """The observation's clearance at points (n, 3), for the fallback's check of the plan it would keep."""
    grid = LocalGrid.from_observation(obs)
    return lambda pts: grid.distance(pts[:, :2])
