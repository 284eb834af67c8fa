"""`flightstack bench startup`: how long the onboard application takes from a cold interpreter to ready, and its
peak memory, with no hardware. Each sample is a fresh process, so every import is paid as at boot (the page cache
may be warm; the first start after power-on is slower by the disk reads).

Phases, as `flightstack run` goes through them before it talks to the vehicle (flightstack/app.py ``_boot``):
import (the command line and ``flightstack.app``), config (onboard, planners and perception YAML), model (the gate,
the planner with its ONNX sessions, the map stage) and ready (the first plan, over an empty map: onnxruntime
allocates on its first run). Targets: ready within 1 s of the interpreter starting, 200 MB peak RSS.

This module imports only the standard library at module level: the child process times every other import.
"""

from __future__ import annotations

import importlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

TARGET_TOTAL_S = 1.0
TARGET_RSS_MB = 200.0
WATCHED = ("torch", "sim", "learning", "open3d", "matplotlib", "pyrealsense2", "scipy", "skimage", "onnxruntime",
           "mavsdk", "pymavlink")
"""Modules whose presence after start-up the figures report (the first three must never load onboard)."""
REPO = Path(__file__).resolve().parent.parent


def bench_startup(config: str | Path | None = None, runs: int = 3, timeout_s: float = 120.0) -> dict[str, Any]:
    """Figures of ``runs`` cold starts (each a fresh interpreter) of the onboard application with ``config``
    (default config/onboard.yaml): the phases of the median start (s), every start's total (s), peak RSS (MB),
    the targets and whether the slowest start and the largest peak met them."""
    if runs < 1:
        raise ValueError(f"runs: must be at least 1, got {runs}")
    config = Path(config) if config is not None else REPO / "config" / "onboard.yaml"
    samples = [_one_start(config, timeout_s) for _ in range(runs)]
    median = sorted(samples, key=lambda s: s["total_s"])[len(samples) // 2]
    worst_total = max(s["total_s"] for s in samples)
    worst_rss = max(s["rss_mb"] for s in samples)
    return {
        **{k: median[k] for k in ("import_s", "config_s", "model_s", "ready_s", "total_s", "rss_mb")},
        "process_s": round(statistics.median(s["process_s"] for s in samples), 3),
        "runs": runs,
        "total_s_each": [s["total_s"] for s in samples],
        "rss_mb_max": worst_rss,
        "targets": {"total_s": TARGET_TOTAL_S, "rss_mb": TARGET_RSS_MB},
        "met": {"total_s": worst_total <= TARGET_TOTAL_S, "rss_mb": worst_rss <= TARGET_RSS_MB},
        "planner": median["planner"],
        "loaded": median["loaded"],
        "config": str(config),
        "python": sys.version.split()[0],
    }


def _one_start(config: Path, timeout_s: float) -> dict[str, Any]:
    env = {**os.environ, "ORT_DISABLE_TELEMETRY": "1", "PYTHONDONTWRITEBYTECODE": "1"}
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "flightstack.bench_startup", str(config)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout_s, check=False)
    process_s = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"the start-up sample failed (exit {done.returncode}):\n{done.stderr.strip()}")
    sample = json.loads(done.stdout.strip().splitlines()[-1])
    sample["process_s"] = process_s
    return sample


def _child(config: str) -> dict[str, Any]:
    """One start, in this (fresh) process: the phases as `flightstack run` boots, up to its first plan."""
    t0 = time.perf_counter()
    # the console script's module first, as at boot: it sets the BLAS thread variables before numpy loads
    importlib.import_module("flightstack.cli")
    importlib.import_module("flightstack.app")
    import numpy as np

    from flightstack.onboard_config import load_onboard_config, load_onboard_perception, repo_path
    from planner.registry import load_planners_config, make_planner
    t1 = time.perf_counter()

    cfg = load_onboard_config(config)
    pcfg = load_planners_config(repo_path(cfg.planner.planners_config))
    perc = load_onboard_perception(repo_path(cfg.camera.perception_config)) if cfg.camera.source != "none" else None
    t2 = time.perf_counter()

    from dataclasses import replace

    from flightstack.stages import MapStage
    from perception.pointcloud import DepthToCloud
    from safety.gate import Gate

    gate = Gate(cfg.gate, cfg.fallback)
    planner = make_planner(cfg.planner.planner, pcfg, repo_path(cfg.planner.model), cfg.planner.rtg, gate.check)
    obs_cfg = cfg.observation
    if perc is not None:
        vmap = replace(perc.voxel_map, shape=tuple(obs_cfg.shape), res_m=obs_cfg.res_m)
        MapStage(DepthToCloud(perc.pointcloud, perc.mount), vmap, tuple(obs_cfg.shape), obs_cfg.res_m,
                 cfg.camera.swept_radius_m)
    t3 = time.perf_counter()

    from planner.observation import build_observation, window_origin

    pos, goal = np.array([0.0, 0.0, -cfg.mission.takeoff_alt_m]), np.array([10.0, 0.0, -cfg.mission.takeoff_alt_m])
    empty = np.zeros(tuple(obs_cfg.shape), dtype=np.uint8)
    obs = build_observation(0.0, empty, window_origin(pos, tuple(obs_cfg.shape), obs_cfg.res_m), pos, np.zeros(3),
                            np.zeros(3), goal, obs_cfg, yaw_rad=0.0, o_known=np.ones(empty.shape, dtype=bool),
                            o_struck=np.zeros(empty.shape, dtype=bool))
    planner.reset(goal)
    planner.plan(obs)
    t4 = time.perf_counter()

    return {"import_s": round(t1 - t0, 3), "config_s": round(t2 - t1, 3), "model_s": round(t3 - t2, 3),
            "ready_s": round(t4 - t3, 3), "total_s": round(t4 - t0, 3), "rss_mb": round(_peak_rss_mb(), 1),
            "planner": cfg.planner.planner, "loaded": [m for m in WATCHED if m in sys.modules]}


def _peak_rss_mb() -> float:
    """Peak resident set of this process (MB): the kernel's high-water mark, else getrusage's."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024.0 * 1024.0) if sys.platform == "darwin" else peak / 1024.0  # bytes on macOS, else kB


if __name__ == "__main__":
    print(json.dumps(_child(sys.argv[1])))
