"""Diagnostic: the reward's cell term on the camera's window and on the ground-truth window, at the same states
(docs/decisions.md D41).

Flies the DT (``--model``, the shipped one by default) with camera sensing at ``--rtg`` on each world and, at
every plan step, counts the occupied cells within delta of the window centre (``planner.reward.reward``, the cell
term of the RTG) on the camera window the DT saw and on the ground-truth (oracle) window at the same state. The
RTG the model was trained on sums that term over N steps with the progress term, so where one sensing's windows
count several times the cells of the other's, the same RTG asks for a different speed. Prints one JSON line per
flight, then the mean ratio:

    .venv/bin/python scripts/cell_term.py --suite random --seeds 800060,800061,800062 --rtg 9.5

Offline only (uses the simulator). Only camera flights: a camera map cannot be rebuilt at a state it was not
flown to, so an oracle flight has no camera window to compare with.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from flightstack.planners import load_planners_config, make_planner, make_sensing
from flightstack.settings import SimConfig, load_sim_config
from planner.reward import reward
from planner.rollout import fly
from sim.oracle import OracleSensing
from sim.world import World
from sim.worlds import make_world


def one_flight(sim: SimConfig, suite: str, seed: int, planner) -> dict:
    """Fly one camera episode, counting the cell term of both windows at each plan step."""
    world = World(make_world(suite, seed, sim.worlds))
    truth = OracleSensing(world, sim.observation)
    camera, oracle, speed = [], [], []

    def count(obs, _plan, state) -> None:
        camera.append(reward(obs.o_map))
        oracle.append(reward(truth.window(state)[0]))
        speed.append(float(np.hypot(*state.vel_ned_m_s[:2])))

    sensing = make_sensing("camera", world, sim.observation, seed=seed)
    log = fly(world, planner, sensing, sim.observation, sim.episode, sim.dynamics, seed=seed, on_step=count)
    return {"suite": suite, "seed": seed, "outcome": log.outcome, "steps": len(camera),
            "camera_cells_mean": round(float(np.mean(camera)), 1),
            "oracle_cells_mean": round(float(np.mean(oracle)), 1),
            "ratio": round(float(np.mean(oracle)) / max(float(np.mean(camera)), 1.0), 3),
            "speed_mean_m_s": round(float(np.mean(speed)), 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", default="random", choices=("grid", "random"))
    ap.add_argument("--seeds", required=True, help="comma-separated world seeds (dev seeds, 800000+)")
    ap.add_argument("--rtg", type=float, required=True)
    ap.add_argument("--model", default=None, help="model directory (default: the shipped model)")
    args = ap.parse_args()
    sim, planners = load_sim_config(), load_planners_config()
    ratios = []
    for seed in (int(s) for s in args.seeds.split(",")):
        row = one_flight(sim, args.suite, seed, make_planner("dt", planners, args.model, args.rtg))
        ratios.append(row["ratio"])
        print(json.dumps({**row, "rtg": args.rtg}), flush=True)
    print(json.dumps({"flights": len(ratios), "ratio_mean": round(float(np.mean(ratios)), 3)}))


if __name__ == "__main__":
    main()
