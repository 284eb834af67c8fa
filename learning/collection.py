"""Running `flightstack collect`: local worker processes by default, or a Ray cluster with ``--ray ADDRESS``.

Workers fly trajectories and return their encoded records; only this process writes files (atomically), so a
cluster needs no shared filesystem and an interrupted run keeps every trajectory it finished. Re-running the same
command resumes: trajectories already on disk are skipped. A different command on the same directory is refused.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from core.config import to_dict
from learning.collect import (
    CollectConfig,
    Perturbed,
    TrajectoryJob,
    draw_endpoints,
    draw_style,
    fit_actions,
    perturb_rng,
    perturbs,
    plan_jobs,
    styled,
)
from learning.dataset import TRAJ_DIR, TrajectoryRecord, build_manifest, encode, pack_maps, write_bytes_atomic
from learning.planners import PlannersConfig, make_planner, make_sensing
from learning.reward import reward
from learning.settings import SimConfig
from planner.observation import Observation
from planner.trajectory import Trajectory
from safety.gate import Gate

SETTINGS_FILE = "collect.json"


class CollectError(Exception):
    """The data directory or the cluster cannot be used; the message says what to do."""


def job_world(job: TrajectoryJob, sim: SimConfig, cfg: CollectConfig) -> tuple[Any, np.ndarray, np.ndarray]:
    """(world, start, goal) of trajectory ``job``: its generated world with the drawn start and goal."""
    from sim.world import World
    from sim.worlds import make_world

    spec = make_world(job.suite, job.world_seed, sim.worlds)
    start, goal = draw_endpoints(World(spec), job, cfg, sim.worlds.layout)
    return World(dataclasses.replace(spec, start_ned_m=tuple(start), goal_ned_m=tuple(goal))), start, goal


def job_meta(job: TrajectoryJob, sim: SimConfig, cfg: CollectConfig, start: np.ndarray, goal: np.ndarray,
             log: Any, style: dict[str, float]) -> dict[str, Any]:
    """The record's ``meta``: what the trajectory was and how its flight ended."""
    return {"index": job.index, "suite": job.suite, "world_seed": job.world_seed, "expert": job.expert,
            "sensing": job.sensing, "start_ned_m": start.tolist(), "goal_ned_m": goal.tolist(),
            "outcome": log.outcome, "flight_time_s": log.t[-1], "obs_shape": list(sim.observation.shape),
            "horizon_s": cfg.horizon_s, "style": style}


def step_record(meta: dict[str, Any], steps: list[Observation], action: np.ndarray, **extra: Any) -> TrajectoryRecord:
    """The record of a flight's steps: their windows (bit-packed) and targets, ``action``, each window's reward
    cells, the last step done, stamps and reference positions; ``extra`` per-step fields as they are."""
    maps = np.stack([o.o_map for o in steps])
    done = np.zeros(len(steps), bool)
    done[-1] = True
    return TrajectoryRecord(meta, pack_maps(maps), np.stack([o.o_target for o in steps]), action,
                            np.array([reward(m) for m in maps]), done, np.array([o.stamp_s for o in steps]),
                            np.stack([o.pos_ned_m for o in steps]), **extra)


def fly_job(job: TrajectoryJob, sim: SimConfig, pcfg: PlannersConfig, cfg: CollectConfig,
            on_policy: dict[str, Any] | None = None) -> tuple[str, bytes, dict]:
    """Fly one expert trajectory (or with ``on_policy``, one relabelled DT flight); returns (name, encoded
    record, summary)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if on_policy is not None:
        return fly_on_policy_job(job, sim, pcfg, cfg, on_policy)
    from sim.rollout import fly

    world, start, goal = job_world(job, sim, cfg)
    steps: list[Observation] = []
    flown: list[Trajectory | None] = []  # the plan flown from each step (expert's or detour), None: the fallback

    def record(obs: Observation, traj: Trajectory | None, _state: Any) -> None:
        steps.append(obs)
        flown.append(traj)

    sensing = make_sensing(job.sensing, world, sim.observation, seed=job.index)
    style = draw_style(job, cfg)
    planner = Perturbed(make_planner(job.expert, styled(pcfg, job.expert, style)), world.distance, cfg,
                        perturb_rng(job), active=perturbs(job, cfg))
    log = fly(world, planner, sensing, sim.observation, sim.episode, sim.dynamics, seed=job.index, on_step=record)
    perturbed = np.array(planner.flags, bool)
    meta = {**job_meta(job, sim, cfg, start, goal, log, style), "perturbed_steps": int(perturbed.sum())}
    executed = fit_actions(steps, [Trajectory.hold(0.0, world.start), *(p for p in flown if p is not None)], cfg)
    rec = step_record(meta, steps, executed, perturbed=perturbed)
    return job.name, encode(rec), {"outcome": log.outcome, "steps": rec.steps, "sim_s": log.sim_s,
                                   "wall_s": log.wall_s}


def on_policy_rtg(job: TrajectoryJob, rtg: tuple[float, float]) -> float:
    """The RTG the DT flies trajectory ``job`` at (a seeded uniform draw within ``rtg``)."""
    return round(float(np.random.default_rng([job.world_seed, job.index, 23]).uniform(*rtg)), 4)


def fly_on_policy_job(job: TrajectoryJob, sim: SimConfig, pcfg: PlannersConfig, cfg: CollectConfig,
                      on_policy: dict[str, Any]) -> tuple[str, bytes, dict]:
    """Fly the DT (``on_policy["model"]``, at a drawn RTG) and label each of its steps with a branch flown by
    the job's expert in its drawn style (``learning/onpolicy.py``)."""
    from learning.onpolicy import fly_relabelled

    t0 = time.perf_counter()
    world, start, goal = job_world(job, sim, cfg)
    sensing = make_sensing(job.sensing, world, sim.observation, seed=job.index)
    style = draw_style(job, cfg)
    expert = make_planner(job.expert, styled(pcfg, job.expert, style))
    rtg = on_policy_rtg(job, tuple(on_policy["rtg"]))
    dt = make_planner("dt", pcfg, on_policy["model"], rtg=rtg, gate=Gate(sim.episode.gate, sim.episode.fallback))
    run = fly_relabelled(world, dt, lambda: copy.deepcopy(expert), sensing, sim.observation, sim.episode,
                         sim.dynamics, cfg, int(on_policy["branch_steps"]), seed=job.index)
    log = run.log
    labelled = int(np.isfinite(run.action).all(axis=1).sum())
    meta = {**job_meta(job, sim, cfg, start, goal, log, style),
            "on_policy": {"model": str(on_policy["model"]), "rtg": rtg, "labelled_steps": labelled}}
    rec = step_record(meta, run.steps, run.action, branch_cells=run.branch_cells, branch_pos=run.branch_pos)
    return job.name, encode(rec), {"outcome": log.outcome, "steps": rec.steps, "sim_s": log.sim_s,
                                   "wall_s": round(time.perf_counter() - t0, 2)}


def _settings(suites: list[str], seed: int, sensing: str, cfg: CollectConfig, sim: SimConfig,
              pcfg: PlannersConfig, on_policy: dict[str, Any] | None = None) -> dict[str, Any]:
    if on_policy is not None:  # the DT flies: its runtime and every episode setting shape the record
        return {"suites": suites, "seed": seed, "sensing": sensing, "collect": to_dict(cfg), "sim": to_dict(sim),
                "planners": to_dict(pcfg), "on_policy": on_policy}
    # Only the experts fly here: the DT runtime section, and sim settings only the DT's runtime reads, do not
    # change what is recorded (so that adding such a setting leaves an existing collection resumable).
    return {"suites": suites, "seed": seed, "sensing": sensing, "collect": to_dict(cfg), "sim": _experts_view(sim),
            "planners": {k: v for k, v in to_dict(pcfg).items() if k != "dt"}}


def _experts_view(obj: Any) -> Any:
    """``to_dict(obj)`` without what cannot change an expert's flight: fields marked ``dt_only`` (D39), and fields
    that hold their ``off`` value (``field(metadata={"off": v})``: a setting whose ``off`` value flies
    exactly as without the setting, D47)."""
    if not dataclasses.is_dataclass(obj):
        return to_dict(obj)
    return {f.name: _experts_view(getattr(obj, f.name)) for f in dataclasses.fields(obj)
            if not f.metadata.get("dt_only") and ("off" not in f.metadata or getattr(obj, f.name) != f.metadata["off"])}


def prepare(out: Path, settings: dict[str, Any]) -> None:
    """Create ``out`` or check that it was collected with the same settings (then the run resumes)."""
    path = out / SETTINGS_FILE
    if path.exists():
        before = json.loads(path.read_text())
        if before != settings:
            diff = sorted(k for k in set(before) | set(settings) if before.get(k) != settings.get(k))
            raise CollectError(f"{out} was collected with other settings ({', '.join(diff)} differ); "
                               "use a new --out or the original command")
        return
    (out / TRAJ_DIR).mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(path, json.dumps(settings, indent=1, sort_keys=True).encode())


def _local(jobs: list[TrajectoryJob], workers: int, args: tuple) -> Iterator[tuple[str, bytes, dict]]:
    if workers <= 1:
        for job in jobs:
            yield fly_job(job, *args)
        return
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        for fut in as_completed([pool.submit(fly_job, job, *args) for job in jobs]):
            yield fut.result()


def _ray(jobs: list[TrajectoryJob], address: str, args: tuple) -> Iterator[tuple[str, bytes, dict]]:
    try:
        import ray
    except ImportError:
        raise CollectError("--ray needs Ray: pip install 'flightstack[cluster]'") from None
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    # 'local' starts a one-node cluster here, bound to loopback only; anything else is an existing cluster.
    local = {"_node_ip_address": "127.0.0.1", "num_cpus": os.cpu_count()} if address == "local" else {}
    try:
        ray.init(address=None if address == "local" else address, include_dashboard=False,
                 log_to_driver=False, ignore_reinit_error=True,
                 runtime_env={"env_vars": {"OMP_NUM_THREADS": "1", "RAY_USAGE_STATS_ENABLED": "0"}}, **local)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise CollectError(f"--ray {address}: cannot connect ({exc})") from None
    remote = ray.remote(fly_job)
    refs = [remote.remote(job, *args) for job in jobs]
    try:
        while refs:
            done, refs = ray.wait(refs, num_returns=1)
            yield ray.get(done[0])
    finally:
        ray.shutdown()


def collect(n: int, suites: list[str], out: Path, seed: int, sensing: str, workers: int, cfg: CollectConfig,
            sim: SimConfig, pcfg: PlannersConfig, ray_address: str | None = None,
            progress: bool = True, on_policy: dict[str, Any] | None = None) -> dict[str, Any]:
    """Collect ``n`` trajectories into ``out`` (resuming), then write the manifest. ``on_policy``
    (``{"model", "onnx_sha256", "rtg": [lo, hi], "branch_steps"}``): relabelled DT flights instead."""
    settings = _settings(suites, seed, sensing, cfg, sim, pcfg, on_policy)
    prepare(out, settings)
    jobs = plan_jobs(n, suites, seed, sensing, cfg)
    todo = [j for j in jobs if not (out / TRAJ_DIR / f"{j.name}.npz").exists()]
    if len(todo) < len(jobs):
        print(f"resuming: {len(jobs) - len(todo)} of {len(jobs)} trajectories already collected", file=sys.stderr)
    args = (sim, pcfg, cfg, on_policy)
    stream = _ray(todo, ray_address, args) if ray_address else _local(todo, workers, args)
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc="collect", unit="traj", disable=not progress,
               file=sys.stderr)
    outcomes: dict[str, int] = {}
    try:
        for name, data, summary in stream:
            write_bytes_atomic(out / TRAJ_DIR / f"{name}.npz", data)
            outcomes[summary["outcome"]] = outcomes.get(summary["outcome"], 0) + 1
            bar.set_postfix(outcomes)
            bar.update()
    finally:
        bar.close()
    return build_manifest(out, settings)
