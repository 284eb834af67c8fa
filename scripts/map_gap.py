"""Diagnostic: how often the DT flies a plan that the camera's map thinks clearer than it is, near obstacles.

Flies the DT on the given worlds with camera sensing and, for every plan it returns, compares the map's clearance
over the plan's first ``--check-s`` seconds with the world's true distance there. Counts the plans whose true
distance is under ``--near-m`` while the map's is more than ``--gap-m`` larger: plans passing an obstacle side the
camera has not seen (docs/decisions.md D34). Prints JSON:

    .venv/bin/python scripts/map_gap.py --model models/dt-modes4-ft --suite random --rtg 8 --seed 800000 \\
        --episodes 10

Offline only (uses the simulator). Figures depend on the model, the worlds and the runtime config.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from flightstack.planners import load_planners_config, make_planner, make_sensing
from flightstack.settings import load_sim_config
from planner.localgrid import LocalGrid
from planner.rollout import fly
from sim.world import World
from sim.worlds import make_world


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="models/dt-default")
    ap.add_argument("--suite", default="random", choices=("grid", "random"))
    ap.add_argument("--rtg", type=float, default=None, help="default: the card's")
    ap.add_argument("--seed", type=int, default=800_000)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--planners-config", default=None)
    ap.add_argument("--check-s", type=float, default=1.5)
    ap.add_argument("--near-m", type=float, default=0.35)
    ap.add_argument("--gap-m", type=float, default=0.05)
    args = ap.parse_args()
    pcfg, sim = load_planners_config(args.planners_config), load_sim_config()
    plans, gaps, outcomes = 0, [], {}
    for seed in range(args.seed, args.seed + args.episodes):
        world = World(make_world(args.suite, seed, sim.worlds))
        planner = make_planner("dt", pcfg, args.model, args.rtg)

        def compare(obs, plan, _state, world=world):
            nonlocal plans
            if plan is None:
                return
            pts = plan.sample(obs.stamp_s + np.linspace(0.0, args.check_s, 16))
            seen = float(LocalGrid.from_observation(obs).distance(pts[:, :2]).min())
            true = float(world.distance(pts).min())
            plans += 1
            if true < args.near_m and seen - true > args.gap_m:
                gaps.append(round(seen - true, 3))

        log = fly(world, planner, make_sensing("camera", world, sim.observation, seed=seed), sim.observation,
                  sim.episode, sim.dynamics, seed=seed, on_step=compare)
        outcomes[log.outcome] = outcomes.get(log.outcome, 0) + 1
    print(json.dumps({"model": args.model, "suite": args.suite, "rtg": args.rtg, "worlds": [args.seed,
                      args.seed + args.episodes - 1], "outcomes": outcomes, "plans": plans,
                      "plans_map_clearer": len(gaps), "max_gap_m": max(gaps, default=0.0)}, indent=1))


if __name__ == "__main__":
    main()
