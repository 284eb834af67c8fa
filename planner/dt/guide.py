"""A local target that points round what blocks the straight way (the DT planner's ``guide_clearance_m``).

The observation's local target lies on the straight segment toward the goal. With an obstacle on that segment
the DT has to find its own way round, and in front of a pillar with the target straight behind it a model can
keep pressing at the pillar: the plan check withholds every plan and the vehicle stands still (docs/decisions.md
D35). Here the target keeps its distance but turns toward the farthest point in sight along the least-cost way to
it on the local map, as EGO-Planner's A* guide path leads its optimizer round obstacles.
"""

from __future__ import annotations

import numpy as np

from planner.experts.common import grid_path, planning_target
from planner.localgrid import LocalGrid
from planner.observation import Observation

_STEP_M = 0.05
"""Spacing of the samples of a sight line."""


def in_sight(grid: LocalGrid, a_xy: np.ndarray, b_xy: np.ndarray, clearance_m: float) -> bool:
    """Whether the straight way from ``a_xy`` to ``b_xy`` keeps ``clearance_m`` on the map, or where ``a_xy`` is
    already closer, never comes closer than there."""
    return _first_in_sight(grid, a_xy, np.asarray(b_xy, dtype=float)[None], clearance_m) == 0


def guided_target(obs: Observation, clearance_m: float, toll: float = 100.0) -> np.ndarray | None:
    """The local target turned round what blocks the straight way to it (NED, (3,)), or None where the straight
    way is clear, the target is within reach of the vehicle's cell, or the map gives no way round.

    The way is the least-cost 8-connected path over the local map to the target (moved off any obstacle): 1 per
    metre where the clearance is at least ``clearance_m``, up to 1 + ``toll`` at an obstacle, so that a vehicle
    already inside that margin finds its way out; occupied cells are impassable. The new target lies toward the
    farthest vertex of that path, within the target's distance, that the vehicle sees in a straight line, at the
    target's distance (or less, to stay inside the window) and height."""
    grid = LocalGrid.from_observation(obs)
    pos = np.asarray(obs.pos_ned_m, dtype=float)
    target = np.asarray(obs.local_target_ned_m, dtype=float)
    here, there = pos[:2], target[:2]
    reach = float(np.linalg.norm(there - here))
    if reach < 2 * grid.res or in_sight(grid, here, there, clearance_m):
        return None
    end = planning_target(grid, obs, clearance_m)
    if end is None:
        return None
    cost = 1.0 + toll * np.clip((clearance_m - grid.clearance) / clearance_m, 0.0, 1.0)
    cost[grid.occupied] = np.inf
    path = grid_path(grid, here, end, cost)
    if path is None or len(path) < 2:
        return None
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    along += np.linalg.norm(path[0] - here)
    cands = path[along <= reach][::-1]
    cands = cands[np.linalg.norm(cands - here, axis=1) >= 2 * grid.res]
    first = _first_in_sight(grid, here, cands, clearance_m)
    if first is None:
        return None
    p = cands[first]
    u = (p - here) / np.linalg.norm(p - here)
    # Turned, the target must still lie inside the window (as the straight one does, with a margin).
    half = np.asarray(grid.shape2d) * grid.res / 2.0 - 2 * grid.res
    dist = min(reach, float(np.min(half / np.maximum(np.abs(u), 1e-9))))
    return np.array([here[0] + dist * u[0], here[1] + dist * u[1], target[2]])


def _first_in_sight(grid: LocalGrid, a_xy: np.ndarray, cands: np.ndarray, clearance_m: float,
                    batch: int = 16) -> int | None:
    """Index of the first of ``cands`` (n, 2) in sight from ``a_xy`` (as :func:`in_sight` says), or None. Each
    sight line is sampled every ``_STEP_M``; the map is asked ``batch`` lines at a time, one query per batch, and a
    batch's lines are built and judged together."""
    a_xy = np.asarray(a_xy, dtype=float)
    for s in range(0, len(cands), batch):
        diff = cands[s:s + batch] - a_xy
        n = _steps(diff)
        pts, first = _sight_lines(a_xy, diff, n)
        d = grid.distance(pts)
        # A line is in sight when no sample comes closer than the clearance, or than its own start where that is
        # closer already (``>=``, not ``<``, so that a NaN sample breaks the sight line).
        floor = np.minimum(clearance_m, d[first]) - 1e-6
        ok = d >= np.repeat(floor, n + 1)
        blocked = np.add.reduceat(~ok, first)
        clear = np.flatnonzero(blocked == 0)
        if len(clear):
            return s + int(clear[0])
    return None


def _steps(diff: np.ndarray) -> np.ndarray:
    """``max(ceil(np.linalg.norm(v) / _STEP_M), 1)`` for each row v of ``diff`` (m, 2). The lengths are taken
    together; only where a length lies so close to a whole number of steps that its last bit could move the ceiling
    (np.linalg.norm's dot product may round differently) is it taken again the way a single line takes it."""
    q = np.sqrt(np.sum(diff * diff, axis=1)) / _STEP_M
    if not np.all(np.isfinite(q)):  # no length to take: the single-line rule raises for it
        return np.array([max(int(np.ceil(np.linalg.norm(v) / _STEP_M)), 1) for v in diff])
    n = np.maximum(np.ceil(q), 1).astype(int)
    close = np.flatnonzero(np.abs(q - np.rint(q)) <= 1e-9 * np.maximum(q, 1.0))
    for i in close:
        n[i] = max(int(np.ceil(np.linalg.norm(diff[i]) / _STEP_M)), 1)
    return n


def _sight_lines(a_xy: np.ndarray, diff: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The samples of the lines from ``a_xy`` by ``diff`` (m, 2), line i in ``n[i]`` steps, concatenated, and the
    index of each line's first sample. Each line is ``a + np.linspace(0, 1, n + 1)[:, None] * diff`` exactly:
    linspace's k · (1 / n) with the last sample set to 1."""
    first = np.concatenate([[0], np.cumsum(n + 1)[:-1]])
    line = np.repeat(np.arange(len(n)), n + 1)
    k = np.arange(len(line)) - first[line]
    frac = k * (1.0 / n)[line]
    frac[first + n] = 1.0
    return a_xy + frac[:, None] * diff[line], first
