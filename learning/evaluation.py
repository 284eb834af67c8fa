"""`flightstack eval`: every planner on the same worlds, the paper's tables, episode files and top-view plots.

World i of a suite comes from seed S + i, so a run is reproducible from its command line. Episodes run in worker
processes; each episode's file is written as soon as it finishes, so an interrupted run loses nothing it flew.
"""

from __future__ import annotations

import json
import os
import sys
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from core.config import to_dict
from learning.planners import PlannersConfig, make_planner, make_sensing
from learning.settings import SimConfig
from safety.gate import Gate
from sim import metrics
from sim.rollout import fly
from sim.world import World
from sim.worlds import make_world

SUMMARY_KEYS = ("flight_dist_m", "avg_vel_m_s", "flight_time_s", "dtw_error_m", "obs_count", "min_clearance_m",
                "mean_clearance_m", "mean_clearance_time_m", "plan_ms_mean", "realtime_factor", "no_plan_frac")


@dataclass(frozen=True)
class EvalJob:
    """One episode: a planner in a world."""

    suite: str
    seed: int
    planner: str
    sensing: str
    sim: SimConfig
    planners: PlannersConfig
    out_dir: str
    reference: bool = False
    """Flown only as the DTW reference (medial on grid worlds when it was not asked for)."""
    rtg: float | None = None
    """The DT's RTG (None for experts)."""
    model_dir: str | None = None
    rtg_switch: tuple[float, float] | None = None
    """(time after start s, new RTG) for the mid-flight switch."""
    speed_m_s: float | None = None
    """The ``straight`` baseline's cruise speed for this row (None: the planners config's)."""

    @property
    def label(self) -> str:
        """Row name: the planner, ``straight@SPEED`` or ``dt@RTG`` (``dt@A>B@Ts`` with a switch)."""
        if self.speed_m_s is not None:
            return f"{self.planner}@{self.speed_m_s:g}"
        if self.rtg is None:
            return self.planner
        label = f"dt@{self.rtg:g}"
        if self.rtg_switch:
            label += f">{self.rtg_switch[1]:g}@{self.rtg_switch[0]:g}s"
        return label


STEP_KINDS = ("no_plan", "gated", "own", "restart", "symmetric", "guided")
"""What flew at a plan step, as each episode row counts it (``<kind>_steps``, ``<kind>_frac``)."""


def episode_name(suite: str, seed: int, label: str) -> str:
    label = label.replace("straight@", "straight-speed")
    return f"{suite}-{seed}-{label.replace('@', '-rtg').replace('>', '-to')}"


def _planner(job: EvalJob, gate: Gate):
    pcfg = job.planners
    if job.speed_m_s is not None:
        pcfg = replace(pcfg, straight=replace(pcfg.straight, speed_m_s=job.speed_m_s))
    planner = make_planner(job.planner, pcfg, job.model_dir, job.rtg, gate)
    if job.rtg_switch:
        from planner.dt.rtg_schedule import ScheduledRTG

        planner = ScheduledRTG(planner, [job.rtg_switch])
    return planner


def run_job(job: EvalJob) -> dict[str, Any]:
    """Fly one episode, write its file, return its row (with the flown positions for DTW and plots)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    spec = make_world(job.suite, job.seed, job.sim.worlds)
    world = World(spec)
    gate = Gate(job.sim.episode.gate, job.sim.episode.fallback)  # one gate for the DT's checks and the loop's
    planner = _planner(job, gate)
    sensing = make_sensing(job.sensing, world, job.sim.observation, seed=job.seed)
    log = fly(world, planner, sensing, job.sim.observation, job.sim.episode, job.sim.dynamics, seed=job.seed,
              gate=gate)
    row = {"planner": job.planner, "label": job.label, "suite": job.suite, "seed": job.seed, "sensing": job.sensing,
           "reference": job.reference, "rtg": job.rtg, "rtg_switch": list(job.rtg_switch) if job.rtg_switch else None,
           "speed_m_s": job.speed_m_s}
    row.update(metrics.episode_metrics(world, log.t, log.pos, log.outcome, log.plan_ms, log.wall_s))
    # How far the true vehicle strayed from the plan it was flying (the estimate's wander included): the margin
    # the gate must hold beyond the vehicle's radius (docs/decisions.md D59).
    err = np.linalg.norm(np.asarray(log.pos)[:, :2] - np.asarray(log.ref)[:, :2], axis=1)
    row["track_p50_m"], row["track_p99_m"] = (round(float(v), 4) for v in np.percentile(err, [50, 99]))
    row["track_max_m"] = round(float(err.max()), 4)
    start_gap = float(np.linalg.norm(world.goal - world.start))
    row["progress"] = round(1.0 - float(np.linalg.norm(world.goal - np.asarray(log.pos[-1]))) / start_gap, 4)
    # Per plan step, from the planner's results as the rollout logged them: steps where the fallback flew
    # (no_plan; gated: the gate refused the planner's plan), that flew the planner's own first plan unmodified
    # (own), the DT runtime's restart or symmetric copy (D25, D23), or whose local target was turned
    # round a blocked straight way (guided, D35).
    steps = [e for e in log.events if e["kind"] == "plan"]
    counts = {"no_plan": sum(e["source"] is None for e in steps),
              "gated": sum(1 for e in log.events if e["kind"] == "no_plan" and e.get("gate")),
              "own": sum(e["own"] for e in steps), "restart": sum(e["source"] == "restart" for e in steps),
              "symmetric": sum(e["source"] == "symmetric" for e in steps),
              "guided": sum(e["guided"] for e in steps)}
    if tuple(counts) != STEP_KINDS:  # a kind counted here and not named there drops from every summary
        raise RuntimeError(f"plan-step kinds {tuple(counts)} differ from STEP_KINDS {STEP_KINDS}")
    for kind, n in counts.items():
        row[f"{kind}_steps"] = n
        row[f"{kind}_frac"] = round(n / max(row["n_plans"], 1), 4)
    name = episode_name(job.suite, job.seed, job.label)
    row["episode_file"] = f"episodes/{name}.json"
    doc = {"planner": job.planner, "suite": job.suite, "seed": job.seed, "sensing": job.sensing,
           "world": spec.to_json(), "config": to_dict(job.sim), "planner_config": to_dict(job.planners),
           "model": _model_id(job), "metrics": row, "events": log.events, "t": log.t, "pos": log.pos, "vel": log.vel,
           "yaw": log.yaw, "ref": log.ref}
    _write_json(Path(job.out_dir) / row["episode_file"], doc)
    return {**row, "_pos": log.pos, "_t": log.t, "_vel": log.vel}


def _model_id(job: EvalJob) -> dict[str, str] | None:
    """The DT's ONNX digests for a DT episode (None for the others): what a resumed episode must have flown."""
    if job.planner != "dt":
        return None
    from learning.planners import DEFAULT_MODEL
    from planner.dt.card import load_card

    return dict(load_card(job.model_dir or DEFAULT_MODEL, check_graphs=False)["onnx_sha256"])


def flown_row(job: EvalJob) -> dict[str, Any] | None:
    """The row of this episode from its file in the output directory, if that file was flown with the same
    world, sensing, row, sim and planner settings and (for the DT) the same model; else None (``--resume``)."""
    path = Path(job.out_dir) / "episodes" / f"{episode_name(job.suite, job.seed, job.label)}.json"
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    same = lambda a, b: json.loads(json.dumps(a)) == b  # noqa: E731  (tuples are lists in the file)
    if not (doc.get("sensing") == job.sensing and doc.get("metrics", {}).get("label") == job.label
            and same(to_dict(job.sim), doc.get("config")) and same(to_dict(job.planners), doc.get("planner_config"))
            and doc.get("model") == _model_id(job)):
        return None
    # a medial flight may have been the DTW reference then and be a row now, or the other way round
    return {**doc["metrics"], "reference": job.reference, "_pos": doc["pos"], "_t": doc["t"], "_vel": doc["vel"]}


def _write_json(path: Path, doc: Any) -> None:
    """Write atomically: a reader never sees half a file."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, separators=(",", ":")))
    tmp.replace(path)


@dataclass(frozen=True)
class DTOptions:
    """How DT rows are flown: one row per RTG value."""

    rtgs: tuple[float, ...] = ()
    model_dir: str | None = None
    rtg_switch: tuple[float, float] | None = None


def _default_rtg(model_dir: str | None) -> float:
    from learning.planners import DEFAULT_MODEL
    from planner.dt.card import load_card

    return float(load_card(model_dir or DEFAULT_MODEL, check_graphs=False).rtg_knob.default)


def _jobs(planners: list[str], suites: list[str], episodes: int, seed: int, sensing: str, sim: SimConfig,
          pcfg: PlannersConfig, out: Path, dt: DTOptions, straight_speeds: tuple[float, ...] = ()) -> list[EvalJob]:
    jobs = []
    for suite in suites:
        for i in range(episodes):
            names = list(planners)
            refs = set()
            if suite == "grid" and "medial" not in names:
                names.append("medial")
                refs.add("medial")
            for p in names:
                if p == "dt":
                    for rtg in dt.rtgs or (_default_rtg(dt.model_dir),):
                        jobs.append(EvalJob(suite, seed + i, p, sensing, sim, pcfg, str(out), rtg=rtg,
                                            model_dir=dt.model_dir, rtg_switch=dt.rtg_switch))
                elif p == "straight" and straight_speeds:
                    jobs += [EvalJob(suite, seed + i, p, sensing, sim, pcfg, str(out), speed_m_s=v)
                             for v in straight_speeds]
                else:
                    jobs.append(EvalJob(suite, seed + i, p, sensing, sim, pcfg, str(out), reference=p in refs))
    return jobs


def run_eval(planners: list[str], suites: list[str], episodes: int, seed: int, out: Path, workers: int,
             sensing: str, sim: SimConfig, pcfg: PlannersConfig, command: str = "",
             progress: bool = True, dt: DTOptions | None = None,
             straight_speeds: tuple[float, ...] = (), resume: bool = False) -> dict[str, Any]:
    """Run the evaluation and write results.json, table.md, episodes/ and plots/ under ``out``;
    ``straight_speeds``: one ``straight@SPEED`` row per cruise speed instead of the one ``straight`` row;
    ``resume``: an episode whose file ``out`` already holds, flown with the same settings and model, is read back
    instead of flown again (an interrupted run goes on where it stopped; the code is assumed unchanged)."""
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    jobs = _jobs(planners, suites, episodes, seed, sensing, sim, pcfg, out, dt or DTOptions(), straight_speeds)
    rows: list[dict[str, Any]] = []
    if resume:
        found = [(job, flown_row(job)) for job in jobs]
        rows = [row for _, row in found if row is not None]
        jobs = [job for job, row in found if row is None]
        if progress:
            print(f"eval: {len(rows)} episodes read back from {out / 'episodes'}, {len(jobs)} to fly",
                  file=sys.stderr)
    complete = True
    bar = tqdm(total=len(jobs), desc="eval", unit="ep", disable=not progress, file=sys.stderr)
    try:
        if workers <= 1:
            for job in jobs:
                rows.append(run_job(job))
                bar.update()
        else:
            with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
                for fut in as_completed([pool.submit(run_job, job) for job in jobs]):
                    rows.append(fut.result())
                    bar.update()
        rows.sort(key=lambda r: (r["suite"], r["seed"], r["label"]))  # however they were flown or read back
    except KeyboardInterrupt:
        complete = False
        print("interrupted: writing results for the episodes flown so far", file=sys.stderr)
    finally:
        bar.close()
    _add_dtw(rows)
    from learning.evalreport import plot_rtg_switch, plot_worlds, render_collisions, render_table

    plot_worlds(rows, sim, out / "plots")
    if dt and dt.rtg_switch:
        plot_rtg_switch(rows, sim, out / "plots")
    for r in rows:
        for key in ("_pos", "_t", "_vel"):
            r.pop(key, None)
    summary = summarize(rows)
    results = {"command": command, "complete": complete, "sensing": sensing, "seed": seed, "episodes": rows,
               "summary": summary}
    _write_json(out / "results.json", results)
    table = render_table(summary, suites, _row_order(planners, rows), command) + "\n" + render_collisions(rows)
    tmp = out / "table.md.tmp"
    tmp.write_text(table)
    tmp.replace(out / "table.md")
    return results


def _row_order(planners: list[str], rows: list[dict[str, Any]]) -> list[str]:
    """Table rows in the order the planners were asked for, DT rows by ascending RTG, straight rows by speed."""
    def labels(planner: str, key: str) -> list[str]:
        return sorted({r["label"] for r in rows if r["planner"] == planner},
                      key=lambda lab: next(r.get(key) or 0.0 for r in rows if r["label"] == lab))

    order: list[str] = []
    for p in planners:
        order += labels(p, "rtg") if p == "dt" else labels(p, "speed_m_s") if p == "straight" else [p]
    return order


def _add_dtw(rows: list[dict[str, Any]]) -> None:
    """DTW error against the medial flight on the same grid world (None where there is no reference)."""
    ref = {(r["suite"], r["seed"]): r["_pos"] for r in rows if r["planner"] == "medial"}
    for r in rows:
        r["dtw_error_m"] = None
        if r["suite"] == "grid" and (r["suite"], r["seed"]) in ref:
            r["dtw_error_m"] = round(metrics.dtw_error(r["_pos"], ref[(r["suite"], r["seed"])]), 4)


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per row label (the planner, or ``dt@RTG``) and suite: success rate and collisions over all episodes; the
    flight figures (distance, speed, time, safety) are means over the successful episodes, as the paper's tables
    average flights."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if not r.get("reference"):
            groups[(r["label"], r["suite"])].append(r)
    out: dict[str, Any] = {}
    for (planner, suite), rs in sorted(groups.items()):
        ok = [r for r in rs if r["success"]]
        s: dict[str, Any] = {"episodes": len(rs), "successes": len(ok), "success_rate": round(len(ok) / len(rs), 4),
                             "collisions": sum(r["collided"] for r in rs),
                             "progress_mean": round(float(np.mean([r["progress"] for r in rs])), 4),
                             "flight_dist_all_m": round(float(np.mean([r["flight_dist_m"] for r in rs])), 3),
                             "min_clearance_m_worst": round(min(r["min_clearance_m"] for r in rs), 4),
                             "track_p99_m_mean": round(float(np.mean([r["track_p99_m"] for r in rs])), 4)}
        for kind in (*STEP_KINDS, "near_time"):  # over all episodes
            s[f"{kind}_frac_all"] = round(float(np.mean([r[f"{kind}_frac"] for r in rs])), 4)
        for key in SUMMARY_KEYS:
            vals = [r[key] for r in ok if r.get(key) is not None]
            s[key] = round(float(np.mean(vals)), 4) if vals else None
        out.setdefault(planner, {})[suite] = s
    return out
