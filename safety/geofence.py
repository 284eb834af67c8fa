"""The geofence: a cylinder or a box about home with an altitude floor and ceiling (numpy only).

Two uses, like PX4's own fence: every plan must stay ``margin_m`` inside it before it flies (a plan that leaves
it is refused with the reason ``geofence``; one that starts outside may only come back), and the vehicle's
reported position outside it is a breach (the application holds, then does ``action``). The fence never changes a
plan: clamping a quintic would fly something the safety gate did not check.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.observation import Observation
from planner.trajectory import Trajectory
from safety.gate import Gate

SHAPES = ("cylinder", "box")
BREACH_ACTIONS = ("hold", "land", "rtl")
"""What PX4 does after a breach (the application leaves offboard first): Hold, Land, or Return to home."""
REASON = "geofence"


@dataclass(frozen=True)
class GeofenceConfig:
    shape: str = field(default="cylinder", metadata={"choices": SHAPES})
    radius_m: float = field(default=100.0, metadata={"min": 1.0, "max": 10000.0})
    """The cylinder's radius about home."""
    half_extents_m: tuple[float, float] = field(default=(100.0, 100.0), metadata={"min": 1.0, "max": 10000.0})
    """The box's half extents north and east of home."""
    floor_m: float = field(default=0.3, metadata={"min": -100.0, "max": 1000.0})
    """Lowest altitude above home (the ground is at 0; take-off and landing are PX4's, not fenced)."""
    ceiling_m: float = field(default=30.0, metadata={"min": 0.5, "max": 1000.0})
    """Highest altitude above home."""
    margin_m: float = field(default=0.2, metadata={"min": 0.0, "max": 50.0})
    """Plans must stay this far inside every face; the vehicle breaches only at the face itself."""
    action: str = field(default="hold", metadata={"choices": BREACH_ACTIONS})
    check_dt_s: float = field(default=0.05, metadata={"min": 0.005, "max": 1.0})
    """Plans are checked at this spacing along their whole duration."""

    def __post_init__(self) -> None:
        if self.ceiling_m - self.floor_m <= 2 * self.margin_m:
            raise ValueError(f"geofence.ceiling_m: {self.ceiling_m} leaves no room above floor_m {self.floor_m} "
                             f"with margin_m {self.margin_m}")
        if min(self.radius_m, *self.half_extents_m) <= self.margin_m:
            raise ValueError(f"geofence.margin_m: {self.margin_m} leaves no room inside the fence")

    def describe(self) -> str:
        if self.shape == "cylinder":
            where = f"radius {self.radius_m:g} m"
        else:
            where = f"box ±{self.half_extents_m[0]:g} N ±{self.half_extents_m[1]:g} E m"
        return f"{where}, {self.floor_m:g}..{self.ceiling_m:g} m above home"


class Geofence:
    """The fence about ``home_ned_m`` (PX4's local NED of home; down positive, so altitude = home_d - d)."""

    def __init__(self, cfg: GeofenceConfig | None = None, home_ned_m: np.ndarray | None = None) -> None:
        self.cfg = cfg or GeofenceConfig()
        home = np.zeros(3) if home_ned_m is None else np.nan_to_num(np.asarray(home_ned_m, float))
        self.home_ned_m = home

    def outside_m(self, points: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """How far each point (n, 3) NED lies outside the fence shrunk by ``margin_m`` (≤ 0: inside), metres."""
        p = np.atleast_2d(np.asarray(points, float)) - self.home_ned_m
        c = self.cfg
        if c.shape == "cylinder":
            horiz = np.hypot(p[:, 0], p[:, 1]) - (c.radius_m - margin_m)
        else:
            hx, hy = c.half_extents_m
            horiz = np.maximum(np.abs(p[:, 0]) - (hx - margin_m), np.abs(p[:, 1]) - (hy - margin_m))
        alt = -p[:, 2]
        vert = np.maximum((c.floor_m + margin_m) - alt, alt - (c.ceiling_m - margin_m))
        out = np.maximum(horiz, vert)
        return np.where(np.isfinite(out), out, np.inf)  # a NaN position is nowhere known: outside

    def contains(self, points: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Whether each point (n, 3) NED lies inside the fence (shrunk by ``margin_m``): bool (n,)."""
        return self.outside_m(points, margin_m) <= 0.0

    def check(self, plan: Trajectory) -> str | None:
        """``geofence`` where ``plan`` leaves the fence less its margin, else None. A plan that starts outside may
        only come back: no point of it lies farther out than its start."""
        t = np.arange(plan.stamp_s, plan.end_s + self.cfg.check_dt_s, self.cfg.check_dt_s)
        out = self.outside_m(plan.sample(t), self.cfg.margin_m)
        if np.all(out <= 0.0):
            return None
        if out[0] > 0.0 and np.all(out <= out[0] + 1e-6) and np.isfinite(out[0]):
            return None
        return REASON

    def clamp_or_refuse(self, plan: Trajectory) -> tuple[Trajectory | None, str | None]:
        """(plan, None) where it stays inside, (None, 'geofence') where it does not: refused, never clamped (see
        the module docstring)."""
        reason = self.check(plan)
        return (plan, None) if reason is None else (None, reason)


class FencedGate:
    """The safety gate followed by the fence, as one ``check(plan, obs)``: the gate's reason, else ``geofence``
    where the gate passes a plan that leaves the fence. ``fence`` is read at each call (home arrives later)."""

    def __init__(self, gate: Gate, fence: Geofence) -> None:
        self.gate, self.fence = gate, fence

    def check(self, plan: Trajectory, obs: Observation) -> str | None:
        reason = self.gate.check(plan, obs)
        return reason if reason is not None else self.fence.check(plan)
