"""The one interface every planner implements (the DT, each expert, the baseline), and the result it returns."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from planner.observation import Observation
from planner.trajectory import Trajectory

SOURCES = ("plan", "restart", "symmetric")
"""How a returned trajectory came about: the planner's first answer (``plan``), or, for the DT runtime, its answer
after the context restarted from the newest step, or under another plane symmetry."""


@dataclass(frozen=True)
class PlanResult:
    """What one ``plan()`` call gives: the trajectory to fly (None: no plan, the fallback flies) and how it came
    about."""

    trajectory: Trajectory | None
    planner: str
    source: str = "plan"
    """One of :data:`SOURCES`; meaningful where ``trajectory`` is not None."""
    guided: bool = False
    """The DT was shown a local target turned round a blocked straight way (a hand-written aid)."""
    reasons: tuple[str, ...] = ()
    """Why plans were withheld on the way, in order (the gate's reasons, or ``no_plan`` for an expert that
    found none); empty when the first plan flew."""
    withheld: Trajectory | None = None
    """The planner's own plan where none is returned because a check refused it (the camera may turn toward
    it to observe what kept it from flying)."""
    timings_ms: Mapping[str, float] = field(default_factory=dict)
    """Where the step's time went, by part (e.g. ``encoder``, ``dt``)."""

    @property
    def own(self) -> bool:
        """Whether a trajectory is returned and it is the planner's first answer to the observation as sensed,
        as it came: no retry or guided target."""
        return self.trajectory is not None and self.source == "plan" and not self.guided

    @property
    def reason(self) -> str | None:
        """Why no trajectory is returned (why the planner's first plan was withheld), or None when one is."""
        if self.trajectory is not None:
            return None
        return self.reasons[0] if self.reasons else "no_plan"


def plan_result(traj: Trajectory | None, planner: str) -> PlanResult:
    """The result of a planner without retries or aids: its trajectory, or none (``no_plan``)."""
    return PlanResult(traj, planner, reasons=() if traj is not None else ("no_plan",))


@runtime_checkable
class Planner(Protocol):
    """A local replanner called at 2 Hz. ``plan`` returns a result whose trajectory is None when it has no
    plan (the fallback acts)."""

    name: str

    def reset(self, goal_ned_m: np.ndarray) -> None:
        """Forget all state from the last flight; the next plans head for ``goal_ned_m``."""

    def plan(self, obs: Observation) -> PlanResult:
        """A result whose trajectory starts at ``obs.stamp_s`` from the observation's reference state."""
