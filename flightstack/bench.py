"""`flightstack bench planners`: each expert's plan-step latency and realtime factor, as JSON.

Latency is measured on the observations of real closed-loop flights (grid and random world, seed 1000, oracle
sensing), one thread. Figures are per plan() call; the realtime factor is simulated seconds per wall second of
the whole loop (sensing, planning, dynamics).
"""

from __future__ import annotations

import os
import platform
from typing import Any

import numpy as np


def _single_thread() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def bench_planners(steps: int = 60, seed: int = 1000) -> dict[str, Any]:
    _single_thread()
    from flightstack.planners import EXPERT_NAMES, load_planners_config, make_planner
    from flightstack.settings import load_sim_config
    from planner.rollout import fly
    from sim.oracle import OracleSensing
    from sim.world import World
    from sim.worlds import make_world

    sim = load_sim_config()
    pcfg = load_planners_config()
    out: dict[str, Any] = {"host": platform.machine(), "python": platform.python_version(), "seed": seed,
                           "min_plan_calls": steps}
    for name in EXPERT_NAMES:
        ms: list[float] = []
        sim_s = wall_s = 0.0
        for suite in ("grid", "random"):
            world = World(make_world(suite, seed, sim.worlds))
            while len(ms) < steps * (1 if suite == "grid" else 2):
                log = fly(world, make_planner(name, pcfg), OracleSensing(world, sim.observation), sim.observation,
                          sim.episode, sim.dynamics, seed=seed)
                ms += log.plan_ms
                sim_s += log.sim_s
                wall_s += log.wall_s
        a = np.asarray(ms)
        out[name] = {"plan_ms_median": round(float(np.median(a)), 3),
                     "plan_ms_p95": round(float(np.percentile(a, 95)), 3),
                     "plan_ms_max": round(float(a.max()), 3), "plan_calls": len(a),
                     "realtime_factor": round(sim_s / wall_s, 1)}
    return out
