"""Diagnostic: how far the camera's map overstates the clearance near obstacles, along recorded flights.

Replays the poses of recorded episodes (``flightstack eval`` episode files) through the simulated camera and the
rolling voxel map at 2 Hz, with no planner, so that every map variant sees the same views. At each window it takes
the cells within ``--radius-m`` of the vehicle that the map has observed and holds free, whose true distance to an
obstacle surface is under ``--near-m``, and counts those whose mapped clearance exceeds the truth by more than
``--gap-m``. ``--protect`` also flies a variant in which cells next to a return are not cleared by the same frame's
rays (docs/decisions.md D35). Each replay also reports the same count for the map with every cell that has held a
return since it entered the window counted occupied (``struck``, D36), and how many such cells lie farther than
``--spurious-m`` from any surface. Prints JSON:

    .venv/bin/python scripts/map_error.py --run runs/dev --glob 'random-*-dt-rtg8.json' --protect

Offline only (uses the simulator).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy import ndimage

from flightstack.planners import make_sensing
from flightstack.settings import SimConfig, load_sim_config
from perception.voxelmap import RollingVoxelMap
from planner.localgrid import LocalGrid
from sim.dynamics import VehicleState
from sim.world import World, WorldSpec


class ProtectedMap(RollingVoxelMap):
    """Cells next to a return of a frame are not cleared by that frame's rays."""

    def _apply(self, hit_w: np.ndarray, free_w: np.ndarray) -> None:
        super()._apply(hit_w, free_w & ~ndimage.binary_dilation(hit_w))


COUNTS = ("windows", "near_free_cells", "overstated", "occupied_cells", "struck_overstated", "struck_cells",
          "struck_extra_columns", "struck_spurious_columns")


def replay(doc: dict, sim: SimConfig, protect: bool, radius_m: float, near_m: float, gap_m: float,
           spurious_m: float) -> dict:
    spec = WorldSpec.from_json(doc["world"])
    world = World(spec)
    sensing = make_sensing("camera", world, sim.observation, seed=spec.seed)
    if protect:
        sensing.map = ProtectedMap(sensing.map_cfg)
    sensing.reset()
    t, pos, yaw = np.array(doc["t"]), np.array(doc["pos"]), np.array(doc["yaw"])
    every = max(round(0.5 / max(t[1] - t[0], 1e-9)), 1)  # the 2 Hz plan rate
    out = dict.fromkeys(COUNTS, 0)
    for k in range(0, len(t), every):
        o_map, origin = sensing.window(VehicleState(float(t[k]), pos[k], np.zeros(3), np.zeros(3), float(yaw[k])))
        grid = LocalGrid(o_map, origin, sim.observation.res_m, sensing.last_known)
        cells = np.argwhere(sensing.last_known.any(axis=2) & ~grid.occupied)
        xy = grid.to_xy(cells)
        sel = np.hypot(*(xy - pos[k][:2]).T) < radius_m
        cells, xy = cells[sel], xy[sel]
        mapped = grid.clearance[cells[:, 0], cells[:, 1]]
        true = world.distance(np.column_stack([xy, np.full(len(xy), pos[k][2])]))
        near = true < near_m
        out["windows"] += 1
        out["near_free_cells"] += int(near.sum())
        out["overstated"] += int((near & (mapped - true > gap_m)).sum())
        out["occupied_cells"] += int(o_map.sum())
        check_map = o_map | sensing.last_struck  # what the plan check sees with dt.check_struck
        sgrid = LocalGrid(check_map, origin, sim.observation.res_m)
        free = ~sgrid.occupied[cells[:, 0], cells[:, 1]]
        s_mapped = sgrid.clearance[cells[:, 0], cells[:, 1]]
        out["struck_overstated"] += int((near & free & (s_mapped - true > gap_m)).sum())
        out["struck_cells"] += int(check_map.sum())
        extra = np.argwhere(sgrid.occupied & ~grid.occupied)
        e_xy = grid.to_xy(extra)
        e_true = world.distance(np.column_stack([e_xy, np.full(len(e_xy), pos[k][2])]))
        out["struck_spurious_columns"] += int((e_true > spurious_m).sum())
        out["struck_extra_columns"] += len(extra)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="an eval output folder (with episodes/)")
    ap.add_argument("--glob", default="random-*-dt-*.json")
    ap.add_argument("--protect", action="store_true", help="also replay with cells next to a return protected")
    ap.add_argument("--radius-m", type=float, default=1.5)
    ap.add_argument("--near-m", type=float, default=0.4)
    ap.add_argument("--gap-m", type=float, default=0.05)
    ap.add_argument("--spurious-m", type=float, default=0.15)
    ap.add_argument("--limit", type=int, default=0, help="replay only the first N matching episodes")
    args = ap.parse_args()
    files = sorted((Path(args.run) / "episodes").glob(args.glob))[:args.limit or None]
    if not files:
        raise SystemExit(f"no episode files match {args.glob} in {args.run}/episodes")
    sim = load_sim_config()
    result = {"episodes": len(files)}
    for name, protect in [("base", False)] + ([("protected", True)] if args.protect else []):
        tot = dict.fromkeys(COUNTS, 0)
        for f in files:
            counts = replay(json.loads(f.read_text()), sim, protect, args.radius_m, args.near_m, args.gap_m,
                            args.spurious_m)
            for key, v in counts.items():
                tot[key] += v
        tot["overstated_frac"] = round(tot["overstated"] / max(tot["near_free_cells"], 1), 4)
        tot["occupied_per_window"] = round(tot["occupied_cells"] / max(tot["windows"], 1), 1)
        tot["struck_overstated_frac"] = round(tot["struck_overstated"] / max(tot["near_free_cells"], 1), 4)
        tot["struck_per_window"] = round(tot["struck_cells"] / max(tot["windows"], 1), 1)
        result[name] = tot
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
