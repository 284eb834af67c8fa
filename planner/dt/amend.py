"""A DT plan pushed out of the clearance floor by the runtime's repair (``repair_iters``, D30)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from planner import quintic
from planner.localgrid import LocalGrid
from planner.trajectory import Trajectory


def pushed_out(traj: Trajectory, grid: LocalGrid, want_m: float, rounds: int,
               refit: Callable[[np.ndarray], Trajectory], passes: Callable[[Trajectory], bool]) -> Trajectory | None:
    """``traj`` pushed out of the clearance floor: the first of up to ``rounds`` rounds whose plan ``passes``, or
    None (also where no sample lies within ``want_m`` any more before one passes).

    Each round moves every sample of the plan that lies within ``want_m`` of a known obstacle outward along the
    map's clearance gradient by the shortfall, then ``refit`` turns the samples' least-squares a3..a5 (3, 3),
    from the same start state, into a plan. The DT's intent (where it heads, how fast) is kept where the way is
    clear; near an obstacle the plan slides along its side (docs/decisions.md D30)."""
    seg = traj.segments[0]
    tau = np.linspace(0.0, seg.duration_s, 11)[1:]
    head = seg.coeffs[:, :3]
    for _ in range(rounds):
        pts = traj.sample(traj.stamp_s + tau)
        d, g = grid.distance_gradient(pts[:, :2])
        norm = np.linalg.norm(g, axis=1)
        low = (d < want_m) & (norm > 1e-6)
        if not low.any():
            break
        pts[low, :2] += ((want_m - d[low]) / norm[low])[:, None] * g[low]
        traj = refit(quintic.fit_tail(head, tau, pts))
        if passes(traj):
            return traj
    return None
