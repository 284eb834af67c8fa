"""`flightstack bench experts` and `flightstack bench planner`: plan-step latencies, as JSON.

``bench_experts``: each expert's plan-step latency and realtime factor, measured on the observations of real
closed-loop flights (grid and random world, seed 1000, oracle sensing), one thread. Figures are per plan() call;
the realtime factor is simulated seconds per wall second of the whole loop (sensing, planning, gate, dynamics).
``bench_dt``: the DT's plan step, below.
"""

from __future__ import annotations

import os
import platform
from typing import Any

import numpy as np


def _single_thread() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def bench_experts(steps: int = 60, seed: int = 1000) -> dict[str, Any]:
    _single_thread()
    from learning.planners import EXPERT_NAMES, load_planners_config, make_planner
    from learning.settings import load_sim_config
    from sim.oracle import OracleSensing
    from sim.rollout import fly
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


def bench_dt(model_dir: str, steps: int = 60, seed: int = 1000) -> dict[str, Any]:
    """``dt_step_ms``: the networks of one DT plan step (encoder + DT forward) in onnxruntime on one thread,
    median over the observations of a real flight (D39); ``dt_step_torch_ms``: the same forward in torch (one
    thread); ``plan_step_ms``: the whole plan step as the loop flies it: the DT runtime's ``plan()`` (the networks,
    the quintic, the guide's path, the gate's check it asks) and the loop's gate check of what it returned;
    ``withheld_step_ms``: a whole plan step whose plan is withheld after a full context of accepted ones: the
    plan, the restart from the newest step (D25) and the 7 symmetric copies (D23), all checked and withheld."""
    _single_thread()
    import dataclasses
    import time

    from learning.settings import load_sim_config
    from planner.dt.policy import DTPlanner
    from safety.gate import Gate

    sim = load_sim_config()
    gate = Gate(sim.episode.gate, sim.episode.fallback)
    planner = DTPlanner(model_dir, check=gate.check)  # the runtime defaults: one thread
    n = max(steps, 10)
    observations = _observations(sim, max(n, planner.k + 10), seed)
    planner.reset(observations[0].goal_ned_m)
    ms, enc_ms, fwd_ms = [], [], []
    for obs in observations[:n]:
        obs = dataclasses.replace(obs)  # a fresh observation: nothing derived from it yet, as onboard
        planner.forget_latents(obs.o_map)  # every step is a new camera map onboard: no latent reuse in the figure
        t0 = time.perf_counter()
        planner.encode(obs.o_map)
        t1 = time.perf_counter()
        planner.forget_latents(obs.o_map)
        result = planner.plan(obs)
        if result.trajectory is not None:
            gate.check(result.trajectory, obs)
        t2 = time.perf_counter()
        if len(planner._ctx):
            planner._predict(planner._context(0))  # the DT forward of the context that step left
        ms.append((t2 - t1) * 1e3)
        enc_ms.append((t1 - t0) * 1e3)
        fwd_ms.append((t1 - t0 + time.perf_counter() - t2) * 1e3)
    withheld_ms = []
    # Every plan too fast: the plan, the restart and all 7 copies are withheld.
    strict = Gate(dataclasses.replace(sim.episode.gate, max_speed_m_s=0.1), sim.episode.fallback).check
    for i in range(planner.k, planner.k + 10):  # a withheld step after a full context of accepted ones
        planner.check = gate.check
        planner.reset(observations[0].goal_ned_m)
        for obs in observations[i - planner.k + 1:i]:
            planner.plan(obs)
        planner.check = strict
        planner.forget_latents(syms=range(1, 8))  # the copies' latents: none kept from before
        t0 = time.perf_counter()
        withheld = planner.plan(dataclasses.replace(observations[i]))
        withheld_ms.append((time.perf_counter() - t0) * 1e3)
        assert withheld.trajectory is None
    planner.check = gate.check
    out = {"model": str(model_dir), "steps": len(ms),
           # the networks alone (encoder + DT forward), without the quintic, the guide and the gate
           "dt_step_ms": round(float(np.median(fwd_ms)), 3), "encoder_ms": round(float(np.median(enc_ms)), 3),
           "plan_step_ms": round(float(np.median(ms)), 3), "plan_step_p95_ms": round(float(np.percentile(ms, 95)), 3),
           "withheld_step_ms": round(float(np.median(withheld_ms)), 3)}
    out.update(_torch_step(model_dir, planner, observations[:n]))
    return out


def _observations(sim: Any, n: int, seed: int) -> list:
    """The observations of an EGO-style flight (grid world ``seed``, oracle sensing), first ``n``."""
    from learning.planners import load_planners_config, make_planner
    from sim.oracle import OracleSensing
    from sim.rollout import fly
    from sim.world import World
    from sim.worlds import make_world

    world = World(make_world("grid", seed, sim.worlds))
    seen: list = []
    fly(world, make_planner("ego", load_planners_config()), OracleSensing(world, sim.observation), sim.observation,
        sim.episode, sim.dynamics, seed=seed, on_step=lambda obs, _t, _s: seen.append(obs))
    return (seen * (n // len(seen) + 1))[:n]


def _torch_step(model_dir: str, planner: Any, observations: list) -> dict[str, Any]:
    try:
        from learning.export import torch_step_ms  # torch: offline only
    except ImportError:
        return {"dt_step_torch_ms": None, "torch": "not installed (pip install 'flightstack[train]')"}
    ms = torch_step_ms(model_dir, [obs.o_map for obs in observations], planner.k)
    return {"dt_step_torch_ms": round(float(np.median(ms)), 3), "torch_threads": 1}
