"""The evaluation's human side: the paper's two tables as Markdown, and top-view plots of each world."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from learning.settings import SimConfig
from sim.world import World
from sim.worlds import make_world

DISPLAY = {"medial": "Medial-based", "ego": "EGO-style", "safe-ego": "Safe EGO", "vigo": "ViGO-style",
           "straight": "Straight (baseline)"}
COLORS = {"medial": "tab:green", "ego": "tab:blue", "safe-ego": "tab:cyan", "vigo": "tab:orange",
          "straight": "tab:gray"}
_SAFETY = {"grid": ("dtw_error_m", "Safety (DTW Error, m)"), "random": ("obs_count", "Safety (Obs Count)")}


def display_name(planner: str) -> str:
    if planner.startswith("dt@"):
        return f"DT (RTG = {planner[3:]})"
    if planner.startswith("straight@"):
        return f"Straight ({planner.split('@')[1]} m/s)"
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
              "from the vehicle centre to an obstacle surface in any episode; Track p99 is the 99th percentile of "
              "the true vehicle's horizontal distance from the plan it flew, a mean over the episodes. Safety is "
              "the DTW error against the medial-axis flight on grid worlds and the number of distinct obstacles "
              "within 0.5 m on random worlds.", ""]
    planners = [p for p in order if p in summary] + sorted(p for p in summary if p not in order)
    for suite in suites:
        key, title = _SAFETY[suite]
        rows = [(p, summary[p][suite]) for p in planners if suite in summary[p]]
        if not rows:
            continue
        n = max(s["episodes"] for _, s in rows)
        lines += [f"## {suite.capitalize()} worlds ({n} episodes per planner)", "",
                  f"| Method | Flight Dist (m) | Avg Vel (m/s) | Flight Time (s) | {title} | Success | Collisions "
                  "| Min Clear. (m) | Track p99 (m) | Plan (ms) | Realtime × |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for p, s in rows:
            lines.append(
                f"| {display_name(p)} | {_fmt(s['flight_dist_m'])} | {_fmt(s['avg_vel_m_s'])} "
                f"| {_fmt(s['flight_time_s'])} | {_fmt(s[key])} | {s['successes']}/{s['episodes']} "
                f"| {s['collisions']} | {_fmt(s['min_clearance_m_worst'])} | {_fmt(s.get('track_p99_m_mean'))} "
                f"| {_fmt(s['plan_ms_mean'])} "
                f"| {_fmt(s['realtime_factor'], 0)} |")
        lines.append("")
    return "\n".join(lines)


def render_collisions(rows: list[dict[str, Any]]) -> str:
    """Markdown: every flight that ended in a collision, named (world, planner, when), with its episode file."""
    hit = sorted((r for r in rows if r.get("collided") and not r.get("reference")),
                 key=lambda r: (r["suite"], r["seed"], r["label"]))
    lines = ["## Collisions", ""]
    if not hit:
        return "\n".join([*lines, "None.", ""])
    lines += ["| World | Method | After (s) | Track p99 (m) | Episode |", "|---|---|---:|---:|---|"]
    for r in hit:
        name = display_name(r["planner"]) if r["planner"] != "dt" else r["label"]
        lines.append(f"| {r['suite']} {r['seed']} | {name} | {_fmt(r['flight_time_s'], 1)} "
                     f"| {_fmt(r.get('track_p99_m'))} | `{r['episode_file']}` |")
    return "\n".join([*lines, ""])


def _color(row: dict[str, Any], rows: list[dict[str, Any]]) -> Any:
    """Experts by name; DT rows along a colormap from safe (low RTG, purple) to efficient (high RTG, yellow)."""
    if row["planner"] != "dt":
        return COLORS.get(row["planner"])
    import matplotlib

    rtgs = sorted({r["rtg"] or 0.0 for r in rows if r["planner"] == "dt"})
    frac = rtgs.index(row["rtg"] or 0.0) / max(len(rtgs) - 1, 1)
    return matplotlib.colormaps["plasma"](0.1 + 0.75 * frac)


def draw_world(ax: Any, world: World, lo: np.ndarray, hi: np.ndarray) -> None:
    from matplotlib.patches import Polygon

    for _, outline in world.footprints():
        if np.all(outline.max(axis=0) > lo) and np.all(outline.min(axis=0) < hi):
            # East (y) to the right and north (x) up: a map as a pilot reads it.
            ax.add_patch(Polygon(outline[:, ::-1], closed=True, color="0.45", lw=0))
    ax.plot(world.start[1], world.start[0], "go", ms=9, label="start")
    ax.plot(world.goal[1], world.goal[0], "r*", ms=14, label="goal")
    ax.set_xlim(lo[1], hi[1])
    ax.set_ylim(lo[0], hi[0])
    ax.set_aspect("equal")
    ax.set_xlabel("east y (m)")
    ax.set_ylabel("north x (m)")


def _view(pts: np.ndarray, margin_m: float = 3.0, min_aspect: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal view box around the points; the narrow side is widened to ``min_aspect`` of the long one, so
    that the obstacles beside the paths stay in the picture."""
    lo, hi = pts[:, :2].min(axis=0) - margin_m, pts[:, :2].max(axis=0) + margin_m
    span = hi - lo
    need = np.maximum(span, min_aspect * span.max())
    centre = (lo + hi) / 2.0
    return centre - need / 2.0, centre + need / 2.0


def plot_worlds(rows: list[dict[str, Any]], sim: SimConfig, out_dir: Path) -> list[Path]:
    """``out_dir/<suite>-<seed>.png``: top view of each world with every planner's flown path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_world: dict[tuple[str, int], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_world[(r["suite"], r["seed"])].append(r)
    written = []
    for (suite, seed), rs in sorted(by_world.items()):
        world = World(make_world(suite, seed, sim.worlds))
        paths = [np.asarray(r["_pos"]) for r in rs]
        pts = np.vstack([*paths, world.start[None], world.goal[None]])
        lo, hi = _view(pts)
        span = hi - lo
        fig, ax = plt.subplots(figsize=(2.0 + 8.0 * span[1] / span.max(), 2.5 + 8.0 * span[0] / span.max()))
        draw_world(ax, world, lo, hi)
        for r, p in zip(rs, paths):
            label = f"{display_name(r['label'])} ({r['outcome']}, {r['flight_time_s']:.1f} s)"
            ax.plot(p[:, 1], p[:, 0], color=_color(r, rs), lw=1.6, label=label)
            if r["collided"]:
                ax.plot(p[-1, 1], p[-1, 0], "rx", ms=10, mew=2)
        ax.set_title(f"{suite} world, seed {seed}")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=2, fontsize=8, framealpha=0.9)
        fig.tight_layout()
        path = out_dir / f"{suite}-{seed}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def plot_rtg_switch(rows: list[dict[str, Any]], sim: SimConfig, out_dir: Path) -> list[Path]:
    """``out_dir/rtg-switch-<suite>-<seed>.png``: the path before and after the RTG change, and the speed over
    time with the change marked (the paper's dynamic-RTG figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for r in rows:
        if r["planner"] != "dt" or not r.get("rtg_switch"):
            continue
        t_sw, rtg_new = r["rtg_switch"]
        t, pos, vel = np.asarray(r["_t"]), np.asarray(r["_pos"]), np.asarray(r["_vel"])
        world = World(make_world(r["suite"], r["seed"], sim.worlds))
        before = t - t[0] < t_sw
        fig, (ax, av) = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1, 1.3]})
        lo, hi = _view(pos)
        draw_world(ax, world, lo, hi)
        ax.plot(pos[before, 1], pos[before, 0], color="tab:purple", lw=2, label=f"RTG {r['rtg']:g}")
        ax.plot(pos[~before, 1], pos[~before, 0], color="tab:orange", lw=2, label=f"RTG {rtg_new:g}")
        if before.any() and (~before).any():
            k = int(np.argmin(before))
            ax.plot(pos[k, 1], pos[k, 0], "kD", ms=8, label=f"switch at {t_sw:g} s")
        ax.legend(loc="upper left", fontsize=8)
        ax.set_title(f"{r['suite']} world, seed {r['seed']}")
        speed = np.linalg.norm(vel[:, :2], axis=1)
        av.plot(t, speed, color="k", lw=1.2)
        av.axvline(t[0] + t_sw, color="tab:red", ls="--", label="RTG change")
        for mask, name in ((before, "before"), (~before, "after")):
            if mask.any():
                av.hlines(speed[mask].mean(), t[mask][0], t[mask][-1], colors="tab:blue", linestyles=":",
                          label=f"mean speed {name}: {speed[mask].mean():.2f} m/s")
        av.set_xlabel("time (s)")
        av.set_ylabel("horizontal speed (m/s)")
        av.grid(alpha=0.3)
        av.legend(fontsize=8)
        fig.tight_layout()
        path = out_dir / f"rtg-switch-{r['suite']}-{r['seed']}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written
