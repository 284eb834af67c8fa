"""Diagnostic: does the reward pay for speed and for closeness in the collected data (docs/decisions.md D37, D38)?

For each progress weight w (reward cells per metre flown nearer the goal, the train config's
``reward_progress_per_m``) it reads the trajectories that reached the goal and prints, as JSON, Spearman
coefficients of the reward the RTG sums (reward timing ``next``, as the default train config):

- per trajectory: against its mean speed (path length / flight time) and against its style s (0: the expert's
  closest margin, 1: its widest), over all experts and per expert;
- per step: against the speed the step flew (its distance to the next step × 2 Hz).

A high RTG can only ask for fast, close flight if the first is positive and the second negative. It also prints
the median N-step RTG (user units: the return / ``--rtg-scale``) of the steps of the widest and of the closest
fifth of the styled trajectories: where on the RTG knob the experts' safe and efficient ends lie.

    .venv/bin/python scripts/reward_speed.py --data DATA [--weights 0,250,500,1000]

Reads only the data (no model, no torch).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from planner.dataset import decode, load_manifest
from planner.reward import n_step_rtg, progress_m
from planner.train_data import step_rewards


def _rho(a: list[float] | np.ndarray, b: list[float] | np.ndarray) -> float | None:
    if len(a) < 3:
        return None
    return round(float(spearmanr(a, b).statistic), 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--weights", default="0,250,500,1000", help="progress weights w, comma-separated")
    ap.add_argument("--n-step", default=2, type=int)
    ap.add_argument("--rtg-scale", default=100.0, type=float)
    args = ap.parse_args()
    weights = [float(w) for w in args.weights.split(",")]
    manifest = load_manifest(args.data)
    trajs = []
    for entry in manifest["files"]:
        if entry["outcome"] != "goal":
            continue
        rec = decode(args.data / entry["file"])
        pos = np.asarray(rec.pos_ned_m, float)
        hop = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1)
        dt = np.diff(rec.stamp_s)
        trajs.append({"expert": rec.meta["expert"], "style": rec.meta.get("style", {}).get("style"),
                      "speed": float(hop.sum() / max(rec.stamp_s[-1] - rec.stamp_s[0], 1e-6)),
                      "step_speed": np.concatenate([hop / np.maximum(dt, 1e-6), [0.0]]),
                      "cells": step_rewards(rec.reward, "next").astype(float),
                      "progress": progress_m(pos, rec.meta["goal_ned_m"])})
    if not trajs:
        raise SystemExit(f"{args.data}: no trajectory reached the goal")
    experts = sorted({t["expert"] for t in trajs})
    out = {"data": str(args.data), "goal_trajectories": len(trajs),
           "mean_speed_m_s": {e: round(float(np.mean([t["speed"] for t in trajs if t["expert"] == e])), 3)
                              for e in experts},
           "weights": {}}
    for w in weights:
        row: dict = {}
        for name in ["all", *experts]:
            sel = [t for t in trajs if name in ("all", t["expert"])]
            mean_r = [float(np.mean(t["cells"] + w * t["progress"])) for t in sel]
            styled = [(t["style"], r) for t, r in zip(sel, mean_r) if t["style"] is not None]
            steps_r = np.concatenate([t["cells"][:-1] + w * t["progress"][:-1] for t in sel])
            steps_v = np.concatenate([t["step_speed"][:-1] for t in sel])
            row[name] = {"mean_reward_per_step": round(float(np.mean(mean_r)), 1),
                         "rho_traj_speed": _rho([t["speed"] for t in sel], mean_r),
                         "rho_traj_style": _rho(*zip(*styled)) if len(styled) >= 3 else None,
                         "rho_step_speed": _rho(steps_v, steps_r)}
        styled_t = sorted((t for t in trajs if t["style"] is not None), key=lambda t: t["style"])
        fifth = max(len(styled_t) // 5, 1)
        for end, sel in (("rtg_closest_fifth", styled_t[:fifth]), ("rtg_widest_fifth", styled_t[-fifth:])):
            rtg = np.concatenate([n_step_rtg(t["cells"] + w * t["progress"], args.n_step) for t in sel])
            row[end] = {"median": round(float(np.median(rtg)) / args.rtg_scale, 2),
                        "mean_speed_m_s": round(float(np.mean([t["speed"] for t in sel])), 3)}
        out["weights"][f"{w:g}"] = row
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
