"""The safety gate: the last check every plan passes before it flies, whichever planner made it (numpy only).

A plan is withheld, with the reason, where within ``check_s`` it is faster than ``max_speed_m_s``, leaves the
altitude band, goes where the camera has not looked or near space it never observed, or comes too close to a
mapped obstacle; the view and clearance rules also cover the fallback's stop after the checked span. Its
margins are fixed: nothing here depends on the RTG (docs/decisions.md D19, D23, D26, D35, D36).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.localgrid import LocalGrid
from planner.observation import Observation, with_struck
from planner.trajectory import Trajectory
from safety.fallback import FallbackConfig, then_stop

REASONS = ("non_finite", "too_fast", "vertical", "unseen", "unsafe")
"""Every reason the gate gives for withholding a plan."""


@dataclass(frozen=True)
class GateConfig:
    check_s: float = field(default=1.5, metadata={"min": 0.0, "max": 10.0})
    """How much of each plan is checked, followed by the stop the fallback would fly from there: after withheld
    replans the fallback keeps a plan while 1 s of it is left (1.5 s of a 2 s plan at 2 Hz), then brakes, so a
    plan clear for 1.5 s could still end in a collision during that stop."""
    min_clearance_m: float = field(default=0.3, metadata={"min": 0.0})
    """A plan that comes closer than this to a known obstacle is withheld (``unsafe``); 0 turns the check off.
    Where the reference is already closer (a late-seen obstacle, a re-anchor), a plan passes only if it gets
    out: never more than ``dip_m`` closer than where it starts, and no closer at all from ``recover_s`` on (a
    plan that may always dip ``dip_m`` lets a planner ratchet in by that much per replan)."""
    dip_m: float = field(default=0.02, metadata={"min": 0.0, "max": 0.2})
    recover_s: float = field(default=0.5, metadata={"min": 0.0})
    """The next replan (2 Hz): where each accepted plan hands over, the clearance may not have shrunk."""
    max_speed_m_s: float = field(default=1.2, metadata={"min": 0.1})
    """A plan faster than this is withheld (``too_fast``): the experts fly 0.8 m/s."""
    max_vertical_m: float = field(default=0.4, metadata={"min": 0.05})
    """A plan that leaves the band of ± this about the goal's altitude is withheld (``vertical``; one already
    outside may only come back): the map window is 1 m tall about the vehicle and the clearance check is
    horizontal, so beyond ±0.5 m nothing is known."""
    view_half_angle_deg: float = field(default=70.0, metadata={"min": 0.0, "max": 180.0})
    """A plan may only go where the forward camera has looked (else ``unseen``): each checked point more than
    ``view_free_m`` from the start must lie within ± this of the heading, widened by ``yaw_rate_deg_s`` for each
    second after ``view_delay_s`` until it is reached. 0 turns it off; it needs the observation's heading."""
    yaw_rate_deg_s: float = field(default=45.0, metadata={"min": 0.0})
    """How fast the heading follows the plan (PX4's MPC_YAWRAUTO_MAX default)."""
    view_delay_s: float = field(default=0.5, metadata={"min": 0.0, "max": 5.0})
    """What the camera turns to shows on the map this much later (three frames make a cell occupied)."""
    view_free_m: float = field(default=0.15, metadata={"min": 0.0})
    """Points this close to the plan's start are not held to the view (the vehicle's own cell and its edge)."""
    unseen_clearance_m: float = field(default=0.3, metadata={"min": 0.0, "max": 1.0})
    """A plan may not come closer than this to space the camera has not observed (``Observation.o_known``), or,
    where its start is already closer, no closer than it (at rest the known space is the vehicle's own cells
    and the camera's cone): an obstacle can stand there unmapped (``unseen``). 0 = off; the oracle knows
    everything, so there it does nothing."""
    check_struck: bool = True
    """Judge plans on a map that also counts occupied every cell that has held a camera return, though rays
    have cleared it since (``Observation.o_struck``): a pillar's side seen at a grazing angle gets few returns
    and many rays past it, so the occupancy map forgets part of it (D36)."""


Checked = tuple[np.ndarray, np.ndarray]
"""(times after the plan's start (n,), points (n, 3)): the plan's first ``check_s`` and the fallback's stop."""


class Gate:
    """The gate as one callable check: ``gate.check(plan, obs)`` is the reason the plan may not fly, or None.

    Within one plan step the same plan is often checked twice: by the DT runtime, which is handed this check,
    and by the loop that flies what it returned. The gate remembers its verdicts for the newest step, keyed by
    the plan object and everything of the observation it reads, so the second check costs nothing."""

    def __init__(self, cfg: GateConfig | None = None, stop: FallbackConfig | None = None):
        self.cfg = cfg or GateConfig()
        self.stop = stop or FallbackConfig()
        self._stamp_s: float | None = None
        self._verdicts: dict[tuple, tuple[Trajectory, str | None]] = {}

    def check(self, traj: Trajectory, obs: Observation) -> str | None:
        """Why ``traj`` may not fly from ``obs`` (one of :data:`REASONS`), or None."""
        if self.cfg.check_struck:
            obs = with_struck(obs)
        if obs.stamp_s != self._stamp_s:
            self._stamp_s, self._verdicts = obs.stamp_s, {}
        # What why_withheld reads of the observation: its map layers (by identity: arrays are not copied between
        # an observation and its guided or struck variants), the window, the heading and the goal's altitude.
        key = (id(traj), id(obs.o_map), id(obs.o_known), obs.map_res_m, tuple(obs.map_origin_ned_m), obs.yaw_rad,
               float(obs.goal_ned_m[2]))
        hit = self._verdicts.get(key)
        if hit is not None and hit[0] is traj:
            return hit[1]
        reason = why_withheld(traj, obs, self.cfg, self.stop)
        self._verdicts[key] = (traj, reason)  # holding the plan keeps its id from being reused this step
        return reason


def checked(traj: Trajectory, obs: Observation, cfg: GateConfig, stop: FallbackConfig) -> Checked:
    """The points the view and clearance rules look at: the plan's first ``check_s`` and the stop after them."""
    return then_stop(traj, obs.stamp_s, cfg.check_s, stop, 16, 8)


def why_withheld(traj: Trajectory, obs: Observation, cfg: GateConfig, stop: FallbackConfig) -> str | None:
    """Why the plan may not fly, judged on ``obs`` as it is, or None."""
    if not traj.is_finite():
        return "non_finite"
    span = obs.stamp_s + np.linspace(0.0, min(cfg.check_s, traj.duration_s), 16)
    if np.linalg.norm(traj.sample(span, 1), axis=1).max() > cfg.max_speed_m_s:
        return "too_fast"
    dev = np.abs(traj.sample(span)[:, 2] - obs.goal_ned_m[2])
    if dev.max() > max(cfg.max_vertical_m, dev[0] + 1e-6):
        return "vertical"
    view = cfg.view_half_angle_deg > 0 and obs.yaw_rad is not None
    if not (view or cfg.unseen_clearance_m > 0 or cfg.min_clearance_m > 0):
        return None
    pts = checked(traj, obs, cfg, stop)  # the three rules below share them
    if view and not seen(pts, obs, cfg):
        return "unseen"
    if cfg.unseen_clearance_m > 0 and not known(pts, obs, cfg):
        return "unseen"
    if cfg.min_clearance_m > 0 and not clear(pts, obs, cfg):
        return "unsafe"
    return None


def seen(pts: Checked, obs: Observation, cfg: GateConfig) -> bool:
    """Whether the checked points lie where the camera looks, or can look by then (``view_half_angle_deg``)."""
    dt, p = pts
    rel = p[:, :2] - p[0, :2]
    far = np.hypot(rel[:, 0], rel[:, 1]) > cfg.view_free_m
    if not far.any():
        return True
    bearing = np.arctan2(rel[far, 1], rel[far, 0])
    off = np.abs((bearing - obs.yaw_rad + np.pi) % (2 * np.pi) - np.pi)
    turned = cfg.yaw_rate_deg_s * np.maximum(dt[far] - cfg.view_delay_s, 0.0)
    allowed = np.radians(cfg.view_half_angle_deg + turned)
    return bool(np.all(off <= allowed))


def known(pts: Checked, obs: Observation, cfg: GateConfig) -> bool:
    """Whether the checked points keep ``unseen_clearance_m`` from unobserved space, or where the start is
    already closer, come no closer than it."""
    _, p = pts
    grid = LocalGrid.from_observation(obs)
    d = grid.unseen_distance(p[:, :2])
    if d is None:
        return True
    # Half a cell of slack: the field is that coarse (a plan from rest crosses a 0.02 m dip where the
    # vehicle's swept cells meet the camera's cone).
    return bool(np.all(d >= min(cfg.unseen_clearance_m, d[0]) - 0.5 * grid.res))


def clear(pts: Checked, obs: Observation, cfg: GateConfig) -> bool:
    """Whether the plan's first ``check_s`` and the stop after them keep clear on the local map."""
    dt, p = pts
    d = LocalGrid.from_observation(obs).distance(p[:, :2])
    if d[0] <= 0.0:  # the map puts the vehicle inside an obstacle: no plan from here is known to be safe
        return False
    if d.min() >= cfg.min_clearance_m:
        return True
    late = dt >= cfg.recover_s - 1e-9
    return bool(d.min() >= d[0] - cfg.dip_m and np.all(d[late] >= d[0] - 1e-6))
