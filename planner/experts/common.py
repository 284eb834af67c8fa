"""Pieces every expert shares: a free planning target, grid A*, and turning a path into a quintic trajectory."""

from __future__ import annotations

import numpy as np
from skimage.graph import MCP_Geometric

from planner import quintic
from planner.localgrid import LocalGrid
from planner.observation import Observation
from planner.trajectory import Trajectory


def planning_target(grid: LocalGrid, obs: Observation, clearance_m: float) -> np.ndarray | None:
    """The local target, moved to the nearest cell with ``clearance_m`` if it lies in or near an obstacle
    (EGO-Planner does the same with a goal inside an obstacle). Horizontal (2,) or None if nothing is free."""
    target = obs.local_target_ned_m[:2]
    if grid.distance(target[None])[0] >= clearance_m:
        return target.copy()
    return grid.nearest_free(target, clearance_m)


def grid_path(grid: LocalGrid, start_xy: np.ndarray, goal_xy: np.ndarray, cost: np.ndarray) -> np.ndarray | None:
    """Least-cost 8-connected path over ``cost`` (nx, ny; inf = blocked) between two points, as cell centres
    (n, 2), or None when unreachable. Dijkstra in C (scikit-image's MCP) rather than a Python A*: ~2 ms on
    100 × 100, where a heapq A* costs tens of milliseconds."""
    start = tuple(np.clip(grid.to_cell(start_xy)[0], 0, np.array(grid.shape2d) - 1))
    goal = tuple(np.clip(grid.to_cell(goal_xy)[0], 0, np.array(grid.shape2d) - 1))
    c = np.array(cost, dtype=float)
    # MCP treats negative/inf costs as impassable; the start cell may be inside the inflated zone, let it go.
    c[start] = min(c[start], 1.0) if np.isfinite(c[start]) else 1.0
    if not np.isfinite(c[goal]):
        return None
    mcp = MCP_Geometric(np.where(np.isfinite(c), c, -1.0), fully_connected=True)
    cum, _ = mcp.find_costs([start], [goal])
    if not np.isfinite(cum[goal]):
        return None
    cells = np.array(mcp.traceback(goal))
    return grid.to_xy(cells)


def resample_path(path_xy: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points every ``spacing_m`` along a polyline (keeps both ends)."""
    path = np.asarray(path_xy, dtype=float)
    if len(path) < 2:
        return path.copy()
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] < 1e-9:
        return path[:1].copy()
    n = max(int(np.ceil(s[-1] / spacing_m)), 1)
    si = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(si, s, path[:, k]) for k in range(path.shape[1])], axis=1)


def time_along(path_xy: np.ndarray, speed_m_s: float, v0_m_s: float, acc_m_s2: float) -> np.ndarray:
    """Arrival time at each path vertex flying at ``speed_m_s`` after ramping from ``v0_m_s`` with ``acc_m_s2``,
    and braking to rest at the end."""
    seg = np.linalg.norm(np.diff(path_xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    # Speed profile v(s) = min(cruise, ramp-up from v0, brake to 0 at the end), then t = ∫ ds / v.
    v = np.minimum.reduce([np.full_like(s, speed_m_s),
                           np.sqrt(np.maximum(v0_m_s, 0.05) ** 2 + 2 * acc_m_s2 * s),
                           np.sqrt(2 * acc_m_s2 * np.maximum(total - s, 0.0)) + 0.05])
    vm = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[0.0], np.cumsum(seg / np.maximum(vm, 1e-3))])


def path_to_trajectory(obs: Observation, path_xy: np.ndarray, speed_m_s: float, horizon_s: float,
                       acc_m_s2: float, name: str, z_ned_m: float | None = None) -> Trajectory:
    """Fit one quintic over ``horizon_s`` to a horizontal path flown at ``speed_m_s`` from the reference state.

    a0..a2 come from the observation's reference state; a3..a5 are a least-squares fit to the path's positions
    over the horizon, weighted toward its start (the part that is flown before the next replan)."""
    head = quintic.head_from_state(obs.pos_ned_m, obs.vel_ned_m_s, obs.acc_ned_m_s2)
    z = obs.local_target_ned_m[2] if z_ned_m is None else z_ned_m
    path = resample_path(path_xy, 0.05)
    t = time_along(path, speed_m_s, float(np.linalg.norm(obs.vel_ned_m_s[:2])), acc_m_s2)
    ts = np.linspace(0.0, horizon_s, 41)[1:]
    pts = np.stack([np.interp(ts, t, path[:, 0]), np.interp(ts, t, path[:, 1]), np.full_like(ts, z)], axis=1)
    weights = np.exp(-ts / horizon_s)
    tail = quintic.fit_tail(head, ts, pts, weights)
    return Trajectory.single(obs.stamp_s, quintic.from_head_tail(head, tail), horizon_s, name)
