"""The evaluation's human side: the paper's two tables as Markdown, and top-view plots of each world."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.settings import SimConfig
from sim.world import World
from sim.worlds import make_world

DISPLAY = {"medial": "Medial-based", "ego": "EGO-style", "safe-ego": "Safe EGO", "vigo": "ViGO-style"}
COLORS = {"medial": "tab:green", "ego": "tab:blue", "safe-ego": "tab:cyan", "vigo": "tab:orange"}
_SAFETY = {"grid": ("dtw_error_m", "Safety (DTW Error, m)"), "random": ("obs_count", "Safety (Obs Count)")}


def display_name(planner: str) -> str:
    if planner.startswith("dt@"):
        return f"DT (RTG = {planner[3:]})"
    return DISPLAY.get(planner, planner)


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "—"
    return f"{v:.{digits}f}"


def render_table(summary: dict[str, Any], suites: list[str], order: list[str], command: str) -> str:
    """Markdown: one table per suite with the paper's columns plus success, collisions, clearance and latency."""
    lines = ["# Evaluation", ""]
    if command:
        lines += [f"Reproduce: `{command}`", ""]
    lines += ["Flight Dist, Avg Vel, Flight Time and Safety are means over the successful episodes (as the paper "
              "averages flights); Success and Collisions count all episodes; Min Clear. is the smallest distance "
              "from the vehicle centre to an obstacle surface in any episode. Safety is the DTW error against the "
              "medial-axis flight on grid worlds and the number of distinct obstacles within 0.5 m on random "
              "worlds.", ""]
    planners = [p for p in order if p in summary] + sorted(p for p in summary if p not in order)
    for suite in suites:
        key, title = _SAFETY[suite]
        rows = [(p, summary[p][suite]) for p in planners if suite in summary[p]]
        if not rows:
            continue
        n = max(s["episodes"] for _, s in rows)
        lines += [f"## {suite.capitalize()} worlds ({n} episodes per planner)", "",
                  f"| Method | Flight Dist (m) | Avg Vel (m/s) | Flight Time (s) | {title} | Success | Collisions "
                  "| Min Clear. (m) | Plan (ms) | Realtime × |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for p, s in rows:
            lines.append(
                f"| {display_name(p)} | {_fmt(s['flight_dist_m'])} | {_fmt(s['avg_vel_m_s'])} "
                f"| {_fmt(s['flight_time_s'])} | {_fmt(s[key])} | {s['successes']}/{s['episodes']} "
                f"| {s['collisions']} | {_fmt(s['min_clearance_m_worst'])} | {_fmt(s['plan_ms_mean'])} "
                f"| {_fmt(s['realtime_factor'], 0)} |")
        lines.append("")
    return "\n".join(lines)


def plot_worlds(rows: list[dict[str, Any]], sim: SimConfig, out_dir: Path) -> list[Path]:
    """``out_dir/<suite>-<seed>.png``: top view of each world with every planner's flown path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    by_world: dict[tuple[str, int], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_world[(r["suite"], r["seed"])].append(r)
    written = []
    for (suite, seed), rs in sorted(by_world.items()):
        world = World(make_world(suite, seed, sim.worlds))
        paths = [np.asarray(r["_pos"]) for r in rs]
        pts = np.vstack([*paths, world.start[None], world.goal[None]])
        lo, hi = pts[:, :2].min(axis=0) - 3.0, pts[:, :2].max(axis=0) + 3.0
        fig, ax = plt.subplots(figsize=(10, 10 * (hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-6) * 0.9 + 1.5))
        for _, outline in world.footprints():
            if np.all(outline.max(axis=0) > lo) and np.all(outline.min(axis=0) < hi):
                # Plot east (y) to the right and north (x) up: a map as a pilot reads it.
                ax.add_patch(Polygon(outline[:, ::-1], closed=True, color="0.45", lw=0))
        for r, p in zip(rs, paths):
            label = f"{display_name(r['planner'])} ({r['outcome']}, {r['flight_time_s']:.1f} s)"
            ax.plot(p[:, 1], p[:, 0], color=COLORS.get(r["planner"], None), lw=1.6, label=label)
            if r["collided"]:
                ax.plot(p[-1, 1], p[-1, 0], "rx", ms=10, mew=2)
        ax.plot(world.start[1], world.start[0], "go", ms=9, label="start")
        ax.plot(world.goal[1], world.goal[0], "r*", ms=14, label="goal")
        ax.set_xlim(lo[1], hi[1])
        ax.set_ylim(lo[0], hi[0])
        ax.set_aspect("equal")
        ax.set_xlabel("east y (m)")
        ax.set_ylabel("north x (m)")
        ax.set_title(f"{suite} world, seed {seed}")
        ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
        fig.tight_layout()
        path = out_dir / f"{suite}-{seed}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written
