"""Diagnostic: the DT open loop on the experts' own states (docs/decisions.md D41).

For each recorded step of the goal trajectories of ``--suite`` in a collection, the model (``--model``, the
shipped one by default) is given the same flight's last K steps (maps, targets and the data's own N-step RTG, as
in training) and predicts a3..a5. Its plan is the expert's flown path over the horizon plus the difference the
predicted tail makes (both share the step's reference state, so the head cancels); the true world gives the
clearance of both. Prints JSON: per band of the expert's clearance, how much nearer the DT's plan comes (median,
mean), how often it is more than 2 cm nearer, and the median of the largest horizontal gap between the two plans
(and, for a several-mode model, between the expert's and the nearest of the DT's modes).

    .venv/bin/python scripts/open_loop.py --data DATA --suite random [--limit 40]

Needs records whose ``action`` is the executed label (the shipped card's ``action_label``). Offline only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from flightstack.settings import load_sim_config
from planner.dataset import decode, load_manifest
from planner.policy import DTPlanner
from planner.reward import n_step_rtg
from planner.train_data import trajectory_rewards
from sim.world import World
from sim.worlds import make_world

BANDS_M = ((0.0, 0.5), (0.5, 0.8), (0.8, 1.2), (1.2, np.inf))


def one_flight(p: DTPlanner, rec, world: World) -> list[tuple[float, float, float, float]]:
    """(expert clearance, DT plan clearance, largest horizontal gap, the same for the nearest of the DT's modes) for
    each step with a whole horizon left; the DT's plan is its most likely mode's."""
    card = p.card
    period = float(np.median(np.diff(rec.stamp_s)))  # the records' step (2 Hz)
    steps = round(p.horizon_s / period)
    tau = np.arange(1, steps + 1) * period
    basis = np.stack([tau ** 3, tau ** 4, tau ** 5])
    pos = np.asarray(rec.pos_ned_m, float)
    maps = rec.o_map(tuple(card["obs_shape"]))
    ret = trajectory_rewards(rec, card["reward_timing"], card.data.get("reward_progress_per_m", 0.0))
    rtg = n_step_rtg(ret, card["n_step"]) / card["rtg_scale"]
    ctx, out = [], []
    for t in range(len(pos) - steps):
        raw = np.array(rec.o_target[t], float)
        if p.planar:
            raw[2::3] = 0.0
        step = (float(p.norm.rtg_in(rtg[t])), p.encode(maps[t]).copy(), p.norm.target_in(raw), np.zeros(9, np.float32))
        ctx = [*ctx, step][-p.k:]
        modes = p._predict(ctx)
        if modes is None:
            continue
        offsets = [((p.norm.action_out(m) - np.asarray(rec.action[t], float)).reshape(3, 3) @ basis).T for m in modes]
        gaps = [float(np.linalg.norm(o[:, :2], axis=1).max()) for o in offsets]
        flown = pos[t + 1:t + 1 + steps]
        out.append((float(world.distance(flown).min()), float(world.distance(flown + offsets[0]).min()), gaps[0],
                    min(gaps)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--suite", default="random", choices=("grid", "random"))
    ap.add_argument("--limit", type=int, default=40, help="goal trajectories to replay")
    ap.add_argument("--model", default="models/dt-default")
    args = ap.parse_args()
    p, sim, worlds, rows, n = DTPlanner(args.model), load_sim_config(), {}, [], 0
    if p.card.data.get("context_actions", True) or p.card.data.get("action_label", "executed") != "executed":
        raise SystemExit(f"{args.model}: needs a card without context actions and with executed labels")
    for entry in load_manifest(args.data)["files"]:
        rec = decode(args.data / entry["file"]) if entry["outcome"] == "goal" else None
        if rec is None or rec.meta["suite"] != args.suite:
            continue
        if n == args.limit:
            break
        n += 1
        key = rec.meta["world_seed"]
        if key not in worlds:
            worlds[key] = World(make_world(args.suite, key, sim.worlds))
        rows += one_flight(p, rec, worlds[key])
    if not rows:
        raise SystemExit(f"{args.data}: no goal trajectory of suite {args.suite}")
    ex, dt, gap, best = (np.array(c) for c in zip(*rows))
    bands = []
    for lo, hi in BANDS_M:
        s = (ex >= lo) & (ex < hi)
        if s.any():
            bands.append({"expert_clearance_m": [lo, None if np.isinf(hi) else hi], "steps": int(s.sum()),
                          "dt_minus_expert_median_m": round(float(np.median(dt[s] - ex[s])), 3),
                          "dt_minus_expert_mean_m": round(float(np.mean(dt[s] - ex[s])), 3),
                          "dt_nearer_share": round(float(np.mean(dt[s] < ex[s] - 0.02)), 3),
                          "largest_gap_median_m": round(float(np.median(gap[s])), 3),
                          "largest_gap_nearest_mode_median_m": round(float(np.median(best[s])), 3)})
    near = ex < 1.2
    print(json.dumps({"data": str(args.data), "suite": args.suite, "trajectories": n, "steps": len(rows),
                      "bands": bands, "within_0_5_m_share_dt": round(float(np.mean(dt[near] < 0.5)), 3),
                      "within_0_5_m_share_expert": round(float(np.mean(ex[near] < 0.5)), 3)}, indent=1))


if __name__ == "__main__":
    main()
