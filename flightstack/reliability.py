"""``flightstack reliability`` (offline): every fault of :mod:`flightstack.sim_faults` injected into a flight of the
whole stack against the simulated PX4 over MAVLink, and ``planner-bad`` over several worlds; the report says, per
fault, the safe state it must end in and its bound, the measured time, the collisions and whether it held.

The flights use short worlds (the grid suite cut to 16 m: take-off, ~8 s of planning through the first pillars,
landing) so that the whole report takes minutes; the fault comes 3 s into planning (T = 10 s after the start).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

from flightstack.sim_faults import FAULTS, Fault

FAULT_AT_S = 10.0
"""Seconds after the start (planning starts ~7 s in)."""
OFFBOARD_REJECT_AT_S = 0.0
"""offboard-reject acts before the application asks for offboard."""


def short_sim_config(sim: Any) -> Any:
    """The sim config with the worlds cut to 16 m (grid pillars from 7 m)."""
    w = sim.worlds
    worlds = dataclasses.replace(w, layout=dataclasses.replace(w.layout, length_m=16.0, lateral_spread_m=1.0),
                                 grid=dataclasses.replace(w.grid, field_start_m=7.0))
    return dataclasses.replace(sim, worlds=worlds)


def fly_faults(planner: str, faults: tuple[Fault, ...], seed: int, sim: Any, perc: Any,
               recorders: tuple = ()) -> dict[str, Any]:
    """One flight of the whole stack over MAVLink through grid world ``seed`` with ``faults``: its summary."""
    from flightstack.onboard_config import load_onboard_config
    from flightstack.sim_flight import fly_over_mavlink
    from sim.world import World
    from sim.worlds import make_world

    ep = sim.episode
    cfg = load_onboard_config()
    cfg = dataclasses.replace(
        cfg, observation=sim.observation, gate=ep.gate, fallback=ep.fallback, setpoints=ep.setpoints,
        planner=dataclasses.replace(cfg.planner, planner=planner),
        mission=dataclasses.replace(cfg.mission, goal_tolerance_m=ep.goal_tolerance_m, time_limit_s=25.0,
                                    hold_s=1.0))
    world = World(make_world("grid", seed, sim.worlds))
    result = fly_over_mavlink(world, cfg, sim.dynamics, perc.sim_camera, perc.mount, ep.vehicle_radius_m,
                              None, seed, progress=False, faults=faults, recorders=recorders)
    return result.summary


def record_short_flight(path: Path, planner: str = "dt", seed: int = 1000, faults: tuple[Fault, ...] = ()
                        ) -> dict[str, Any]:
    """One short flight (see the module docstring) recorded to ``path``: its summary."""
    from learning.settings import load_perception_config, load_sim_config
    from recorder.writer import Recorder

    sim, perc = short_sim_config(load_sim_config()), load_perception_config()
    return fly_faults(planner, faults, seed, sim, perc, (Recorder(path).start(),))


def write_reliability(out: Path, planner: str, bad_episodes: int, command: str) -> dict[str, Any]:
    from learning.settings import load_perception_config, load_sim_config

    sim, perc = short_sim_config(load_sim_config()), load_perception_config()
    started = time.perf_counter()
    rows: list[dict[str, Any]] = []
    for name in FAULTS:
        at = OFFBOARD_REJECT_AT_S if name == "offboard-reject" else FAULT_AT_S
        seeds = range(1000, 1000 + bad_episodes) if name == "planner-bad" else (1000,)
        for seed in seeds:
            summary = fly_faults(planner, (Fault(name, at),), seed, sim, perc)
            outcome = (summary.get("faults") or [{}])[0]
            rows.append({"seed": seed, **outcome, "collided": summary["collided"],
                         "outcome": summary["outcome"], "interventions": summary["interventions"],
                         "min_clearance_m": summary["min_clearance_m"]})
            print(f"{name} (world {seed}): {outcome.get('time_to_safe_s')} s, held {outcome.get('held')}, "
                  f"collided {summary['collided']}", flush=True)
    wall = time.perf_counter() - started
    summary = _summarize(rows, wall)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(_render(rows, summary, command))
    (out.with_suffix(".json")).write_text(json.dumps({"command": command, "rows": rows, "summary": summary},
                                                     indent=2, default=str) + "\n")
    return {"rows": rows, "summary": summary}


def _summarize(rows: list[dict[str, Any]], wall_s: float) -> dict[str, Any]:
    bad = [r for r in rows if r.get("fault") == "planner-bad"]
    return {"flights": len(rows), "collisions": sum(r["collided"] for r in rows),
            "all_held": all(r.get("held") and not r["collided"] for r in rows),
            "planner_bad_episodes": len(bad), "planner_bad_collisions": sum(r["collided"] for r in bad),
            "planner_bad_gate_refusals": sum(r["interventions"]["gate_refusals"] for r in bad),
            "wall_min": round(wall_s / 60.0, 1)}


def _render(rows: list[dict[str, Any]], summary: dict[str, Any], command: str) -> str:
    lines = ["# Reliability: every fault against the simulated PX4", "",
             f"Generated by `{command}` ({summary['wall_min']} min on this machine). Each row is one flight of the "
             "whole stack (the flight application over MAVLink against the simulated PX4, `px4_sih`, in real "
             f"time) through grid world 1000 cut to 16 m, the fault injected {FAULT_AT_S:g} s after the start "
             "(planning starts ~7 s in; offboard-reject at the start). The time is from the injection to the "
             "first moment the safe state held, polled at 100 Hz from a thread of its own (so it goes on timing "
             "while the event loop hangs); planner faults are timed from the planner's first bad output to the "
             "step that left the fallback flying. Collisions are judged on the simulated PX4's true position.", "",
             "| fault | safe state | bound (s) | measured (s) | held | collisions | what the stack did |",
             "|---|---|---:|---:|:---:|---:|---|"]
    for r in rows:
        if r.get("fault") == "planner-bad" and r["seed"] != 1000:
            continue
        t = r.get("time_to_safe_s")
        did = f"{r.get('mode_after', '?')}, PX4 {r.get('vehicle_mode_after', '?')}"
        lines.append(f"| {r.get('fault')} | {r.get('safe_state')} | {r.get('bound_s')} | "
                     f"{'—' if t is None else f'{t:.3f}'} | {'yes' if r.get('held') else '**no**'} | "
                     f"{int(r['collided'])} | {did} |")
    bad = [r for r in rows if r.get("fault") == "planner-bad"]
    lines += ["", f"## planner-bad over {len(bad)} worlds", "",
              "The planner's every plan aims at the nearest mapped obstacle from the fault on; the gate must refuse "
              "them all.", "", "| world | collided | gate refusals | bad plans | measured (s) | held |",
              "|---|---:|---:|---:|---:|:---:|"]
    for r in bad:
        t = r.get("time_to_safe_s")
        lines.append(f"| grid {r['seed']} | {int(r['collided'])} | {r['interventions']['gate_refusals']} | "
                     f"{r.get('bad_outputs', '—')} | {'—' if t is None else f'{t:.3f}'} | "
                     f"{'yes' if r.get('held') else '**no**'} |")
    lines += ["", f"Total: {summary['flights']} flights, {summary['collisions']} collisions; planner-bad: "
              f"{summary['planner_bad_collisions']} collisions in {summary['planner_bad_episodes']} worlds, "
              f"{summary['planner_bad_gate_refusals']} gate refusals. Every fault held: "
              f"{'yes' if summary['all_held'] else 'no'}.", ""]
    return "\n".join(lines)
