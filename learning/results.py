"""`flightstack results`: the learned planner's evidence, in one command, as one Markdown report.

Runs, on held-out worlds (seeds from 900000, never collected nor tuned on): the DT at several RTG values beside
every expert and the straight baseline with camera sensing, the same with oracle sensing, a mid-flight RTG
switch, and the DT step benchmark; then checks the learned planner's claims against the measured figures and
writes the report with its tables and figures. Every number in the report comes from the runs it makes.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

from scipy.stats import spearmanr

from core.config import to_dict
from learning.evalreport import display_name, render_table
from learning.evaluation import STEP_KINDS, DTOptions, run_eval
from learning.frontier import frontier_claim, knob_rows, plot_frontier
from learning.planners import BASELINE_NAMES, EXPERT_NAMES, PlannersConfig
from learning.settings import SimConfig
from planner.straight import StraightConfig

HELD_OUT_SEED = 900_000
RHO_TIME, RHO_CLEARANCE = -0.9, -0.7
"""The RTG must order the flights: Spearman over the RTGs at most these."""
MIN_GOALS, MIN_OWN = 0.95, 0.90
"""At every RTG: the share of goals reached, and of plan steps the model's own plan flies (worst suite)."""
STRAIGHT_SPEEDS = (0.6, 0.8, 1.0, 1.2)
"""The baseline's cruise speeds on the frontier (camera sensing)."""


def _dt_rows(results: dict[str, Any], suite: str) -> list[tuple[float, dict[str, Any]]]:
    return [(rtg, v) for rtg, _, v in knob_rows(results["summary"], suite, "dt")]


def _pairs(x: list[float], y: list[float | None]) -> tuple[list[float], list[float]]:
    keep = [(a, b) for a, b in zip(x, y) if b is not None]
    return [a for a, _ in keep], [b for _, b in keep]


def _spearman(x: list[float], y: list[float]) -> float | None:
    if len(x) < 3 or len(set(y)) < 2:
        return None
    return round(float(spearmanr(x, y)[0]), 3)


def check_claims(results: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's claims, each with the measured figures and whether it holds."""
    s = results["summary"]
    claims = []
    for suite, key, what in (("grid", "dtw_error_m", "DTW error"), ("random", "obs_count", "obstacle count")):
        rows = _dt_rows(results, suite)
        if not rows or "ego" not in s or suite not in s["ego"]:
            continue
        low_rtg, low = rows[0]
        high_rtg, high = rows[-1]
        ego = s["ego"][suite]
        claims.append({"claim": f"{suite}: at the safe end (RTG {low_rtg:g}) {what} below EGO-style's",
                       "measured": f"DT {low[key]} vs EGO-style {ego[key]}",
                       "holds": low[key] is not None and ego[key] is not None and low[key] < ego[key]})
        experts = {e: s[e][suite]["flight_time_s"] for e in EXPERT_NAMES
                   if e in s and suite in s[e] and s[e][suite]["flight_time_s"] is not None}
        best = min(experts.values()) if experts else None
        claims.append({"claim": f"{suite}: at the efficient end (RTG {high_rtg:g}) flight time below every expert's",
                       "measured": f"DT {high['flight_time_s']} s vs fastest expert {best} s "
                                   f"({min(experts, key=experts.get) if experts else '—'})",
                       "holds": None not in (high["flight_time_s"], best) and high["flight_time_s"] < best})
        rtgs = [r for r, _ in rows]
        rho_t = _spearman(*_pairs(rtgs, [v["flight_time_s"] for _, v in rows]))
        rho_c = _spearman(*_pairs(rtgs, [v["mean_clearance_m"] for _, v in rows]))
        rho_ct = _spearman(*_pairs(rtgs, [v.get("mean_clearance_time_m") for _, v in rows]))
        claims.append({"claim": f"{suite}: over {len(rows)} RTG values Spearman(RTG, flight time) ≤ {RHO_TIME} and "
                                f"Spearman(RTG, mean clearance per metre of path) ≤ {RHO_CLEARANCE}",
                       "measured": f"Spearman(RTG, flight time) = {rho_t}, Spearman(RTG, mean clearance) = {rho_c} "
                                   f"(per second of flight: {rho_ct})",
                       "holds": len(rows) >= 5 and rho_t is not None and rho_c is not None and rho_t <= RHO_TIME
                       and rho_c <= RHO_CLEARANCE})
        frontier = frontier_claim(s, suite)
        if frontier is not None:
            claims.append(frontier)
    per_rtg = sorted(((float(lab[3:]), per) for lab, per in s.items() if lab.startswith("dt@")), key=lambda r: r[0])
    if per_rtg:
        def total(per: dict[str, Any], key: str) -> int:
            return sum(v[key] for v in per.values())

        ok = [(r, total(per, "successes"), total(per, "collisions"), total(per, "episodes")) for r, per in per_rtg]
        claims.append({"claim": f"at every RTG ≥ {100 * MIN_GOALS:.0f} % goals and no collision",
                       "measured": ", ".join(f"RTG {r:g}: {g}/{n} goals, {c} collisions" for r, g, c, n in ok),
                       "holds": all(g >= MIN_GOALS * n and c == 0 for _, g, c, n in ok)})
        own = [(r, [v["own_frac_all"] for v in per.values() if "own_frac_all" in v]) for r, per in per_rtg]
        claims.append({"claim": f"at every RTG the model's own plan flies ≥ {100 * MIN_OWN:.0f} % of plan steps",
                       "measured": ", ".join(f"RTG {r:g}: {100 * min(f):.0f} %" for r, f in own if f),
                       "holds": all(f and min(f) >= MIN_OWN for _, f in own)})
    return claims


def _claims_md(claims: list[dict[str, Any]]) -> list[str]:
    lines = ["| claim | measured | holds |", "|---|---|:---:|"]
    lines += [f"| {c['claim']} | {c['measured']} | {'yes' if c['holds'] else '**no**'} |" for c in claims]
    return lines


def _table_body(results: dict[str, Any], suites: list[str], order: list[str]) -> list[str]:
    table = render_table(results["summary"], suites, order, "")
    body = [ln.replace("## ", "#### ") for ln in table.splitlines()[4:]]  # drop the title and the preamble
    return [*body, ""] if body and body[-1] else body  # a table must end before the next paragraph


def _copy_plots(run_dir: Path, dest: Path, prefix: str, count: int) -> list[str]:
    dest.mkdir(parents=True, exist_ok=True)
    names = []
    for suite in ("grid", "random"):
        for p in sorted((run_dir / "plots").glob(f"{suite}-*.png"))[:count]:
            target = dest / f"{prefix}-{p.name}"
            shutil.copy(p, target)
            names.append(target.name)
    for p in sorted((run_dir / "plots").glob("rtg-switch-*.png")):
        target = dest / f"{prefix}-{p.name}"
        shutil.copy(p, target)
        names.append(target.name)
    return names


def _rel(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


_STEP_LABELS = {"own": "own plan", "no_plan": "no plan", "gated": "gate refused", "restart": "restart",
                "symmetric": "symmetric copy", "guided": "guided"}
PROVENANCE = tuple((k, _STEP_LABELS[k]) for k in ("own", *(k for k in STEP_KINDS if k != "own")))
"""The shares of plan steps by what flew (every one of ``STEP_KINDS``, the own plan first), labelled as the
progress table gives them; a kind without a label fails at import rather than drop from the table."""


def _progress_md(results: dict[str, Any], order: list[str]) -> list[str]:
    """Over all episodes (failed ones too): how far along the start-goal line each row got, and what flew."""
    lines = ["| Method | suite | episodes | success | collisions | mean progress to goal | mean distance flown (m) "
             "| time within 0.5 m | " + " | ".join(name for _, name in PROVENANCE) + " |",
             "|---|---|---:|---:|---:|---:|---:|---:|" + "---:|" * len(PROVENANCE)]
    for lab in order:
        for suite, v in sorted(results["summary"].get(lab, {}).items()):
            lines.append(f"| {display_name(lab)} | {suite} | {v['episodes']} | {v['successes']} | {v['collisions']} "
                         f"| {100 * v['progress_mean']:.0f} % | {v['flight_dist_all_m']:.1f} "
                         f"| {100 * v['near_time_frac_all']:.0f} % | "
                         + " | ".join(f"{100 * v[f'{k}_frac_all']:.0f} %" for k, _ in PROVENANCE) + " |")
    return lines


def _clearance_md(results: dict[str, Any], order: list[str]) -> list[str]:
    """Mean clearance of the successful flights, per metre of path (the claims' measure) and per second of flight."""
    def cell(v: dict[str, Any] | None, key: str) -> str:
        return "—" if v is None or v.get(key) is None else f"{v[key]:.3f}"

    lines = ["| Method | grid, per metre (m) | grid, per second (m) | random, per metre (m) | random, per second (m) |",
             "|---|---:|---:|---:|---:|"]
    for lab in order:
        per = results["summary"].get(lab, {})
        lines.append(f"| {display_name(lab)} | " + " | ".join(
            cell(per.get(suite), key) for suite in ("grid", "random")
            for key in ("mean_clearance_m", "mean_clearance_time_m")) + " |")
    return lines


README_BEGIN = "<!-- shipped-model figures: written by `flightstack results --readme README.md` -->"
README_END = "<!-- end of shipped-model figures -->"


def readme_block(evaluation: dict[str, Any], command: str) -> list[str]:
    """The README's table of the shipped model beside the experts and the baseline, camera sensing, from the
    model's ``evaluation.json``: the knob's ends, every expert, the baseline."""
    summary = evaluation["summary"]["camera"]
    dts = sorted((lab for lab in summary if lab.startswith("dt@")), key=lambda lab: float(lab[3:]))
    # the baseline at its configured speed (one row of the frontier's speeds)
    base = [n for b in BASELINE_NAMES for n in (b, f"{b}@{StraightConfig().speed_m_s:g}") if n in summary]
    rows = [dts[0], dts[-1], *[n for n in EXPERT_NAMES if n in summary], *base] if dts else []

    def cell(v: dict[str, Any] | None, key: str, digits: int = 2) -> str:
        return "—" if v is None or v.get(key) is None else f"{v[key]:.{digits}f}"

    lines = [README_BEGIN, "", f"Held-out worlds {evaluation['seeds'][0]}–{evaluation['seeds'][1]} of each suite, "
             f"camera sensing (`{command}`; all figures in the report it writes):", "",
             "| Method | grid: success | time (s) | DTW (m) | random: success | time (s) | obstacles near "
             "| own plans |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for lab in rows:
        g, r = summary[lab].get("grid"), summary[lab].get("random")
        own = [v["own_frac_all"] for v in (g, r) if v is not None and "own_frac_all" in v]
        ok = [f"{v['successes']}/{v['episodes']}" if v else "—" for v in (g, r)]
        lines.append(f"| {display_name(lab)} | {ok[0]} | {cell(g, 'flight_time_s', 1)} | {cell(g, 'dtw_error_m')} "
                     f"| {ok[1]} | {cell(r, 'flight_time_s', 1)} | {cell(r, 'obs_count', 1)} "
                     f"| {'—' if not own else f'{100 * sum(own) / len(own):.0f} %'} |")
    return [*lines, "", README_END]


def write_readme_block(readme: Path, block: list[str]) -> None:
    """Replace the text between the README's markers (inclusive) with ``block``."""
    text = readme.read_text()
    if README_BEGIN not in text or README_END not in text:
        raise ValueError(f"{readme}: no shipped-model block (the lines {README_BEGIN!r} … {README_END!r})")
    head, rest = text.split(README_BEGIN, 1)
    tail = rest.split(README_END, 1)[1]
    readme.write_text(head + "\n".join(block) + tail)


def build_report(model_dir: Path, rtgs: tuple[float, ...], episodes: int, workers: int, runs: Path, out_md: Path,
                 sim: SimConfig, pcfg: PlannersConfig, switch: tuple[float, float, float],
                 planners_config: Path | None = None, readme: Path | None = None,
                 dynamics: str | None = None, resume: bool = False) -> dict[str, Any]:
    """Run everything and write ``out_md`` (figures beside it in ``<stem>/``). Returns the claims.
    ``planners_config``: the YAML ``pcfg`` came from, named in every command the report prints (None: the
    default); ``readme``: a README whose shipped-model block is rewritten from the figures; ``dynamics``: the
    vehicle preset ``sim`` flies, named in every command (None: the sim YAML's own). The figures go to the
    model's ``evaluation.json``, or ``evaluation-<preset>.json`` for another vehicle. ``resume``: the episodes
    ``runs`` already holds from the same settings are read back (``run_eval``)."""
    from learning.bench import bench_dt

    planners = ["dt", *EXPERT_NAMES, *BASELINE_NAMES]
    dt = DTOptions(rtgs, str(model_dir))
    order = [f"dt@{r:g}" for r in rtgs] + list(EXPERT_NAMES)
    order_cam = order + [f"straight@{v:g}" for v in STRAIGHT_SPEEDS]
    order += list(BASELINE_NAMES)
    t0 = time.perf_counter()
    cmd = (f"flightstack eval --planners {','.join(planners)} --rtg {','.join(f'{r:g}' for r in rtgs)} "
           f"--suite both --episodes {episodes} --seed {HELD_OUT_SEED} --model {_rel(model_dir)}")
    pc = "" if planners_config is None else f" --planners-config {_rel(planners_config)}"
    if dynamics is not None:
        pc += f" --dynamics {dynamics}"
    cmd += pc
    res = {}
    speeds = f" --straight-speeds {','.join(f'{v:g}' for v in STRAIGHT_SPEEDS)}"
    for sensing in ("camera", "oracle"):  # the frontier's straight speeds with the drone's own view
        frontier = sensing == "camera"
        res[sensing] = run_eval(planners, ["grid", "random"], episodes, HELD_OUT_SEED, runs / sensing, workers,
                                sensing, sim, pcfg, command=f"{cmd}{speeds if frontier else ''} --sensing {sensing} "
                                                        f"--out {runs / sensing}",
                                dt=dt, straight_speeds=STRAIGHT_SPEEDS if frontier else (), resume=resume)
    t_sw, r0, r1 = switch
    res["switch"] = run_eval(["dt"], ["grid", "random"], 1, HELD_OUT_SEED, runs / "switch", workers, "camera", sim,
                             pcfg, dt=DTOptions((r0,), str(model_dir), (t_sw, r1)), resume=resume)
    bench = {**bench_dt(str(model_dir), 60), "model": _rel(model_dir)}  # the report names paths from the repo
    wall = time.perf_counter() - t0
    claims = {s: check_claims(res[s]) for s in ("camera", "oracle")}
    fig_dir = out_md.parent / out_md.stem
    if fig_dir.exists():
        shutil.rmtree(fig_dir)
    figs = {s: _copy_plots(runs / s, fig_dir, s, 2) for s in ("camera", "switch")}
    for name in ("loss_autoencoder.png", "loss_dt.png"):
        if (model_dir / name).exists():
            shutil.copy(model_dir / name, fig_dir / name)
    frontiers = [f"frontier-{suite}.png" for suite in ("grid", "random")
                 if plot_frontier(res["camera"]["summary"], suite, EXPERT_NAMES, fig_dir / f"frontier-{suite}.png")]
    card = json.loads((model_dir / "card.json").read_text())
    report_cmd = (f"flightstack results --model {_rel(model_dir)} --episodes {episodes} "
                  f"--rtg {','.join(f'{r:g}' for r in rtgs)} --rtg-switch {t_sw:g}:{r0:g}:{r1:g}{pc} "
                  f"--out {_rel(out_md)}")
    lines = [
        "# Results: the RTG-conditioned DT planner", "",
        f"Generated by `{report_cmd}` ({wall / 60:.0f} min on this machine). Worlds: held-out seeds {HELD_OUT_SEED}–"
        f"{HELD_OUT_SEED + episodes - 1} of each suite, never collected and never used for tuning. "
        f"Model `{_rel(model_dir)}`: trained on `{card['data_digest'][:12]}…`, N-step RTG N = {card['n_step']}, "
        f"RTG range seen in training [{card['rtg_range'][0]:g}, {card['rtg_range'][1]:g}] "
        f"({card.get('rtg_units', '')}).", "",
        "Rows `DT (RTG = r)` are one model flown at each RTG; the experts are the training experts at 0.8 m/s; "
        "`Straight` cruises toward the same local target without a map, at each speed with camera sensing and at "
        "0.8 m/s (`Straight (baseline)`) with oracle sensing. Every plan of every row passes the same safety gate "
        "and fallback.",
        "", "## Claims, camera sensing (the drone's own view)", "", *_claims_md(claims["camera"]), "",
        "Mean clearance is the mean distance from the path to an obstacle surface per metre of path (the path "
        "resampled every 0.1 m, as for DTW); the mean over the flight's time samples is beside it. A faster flight "
        "spends about the same seconds in the open start and goal areas and fewer among the obstacles, so its mean "
        "per second can rise with its speed alone, wherever its path goes (D49):", "",
        *_clearance_md(res["camera"], order_cam), "",
        "## The trade-off frontier, camera sensing", "",
        "Each point is one row's mean over its successful flights: the DT at each RTG, the baseline at each cruise "
        "speed, each expert at 0.8 m/s. A row beyond another flies no slower with no less clearance (random worlds: "
        "no more obstacles within 0.5 m).", "", *[f"![{n}]({fig_dir.name}/{n})" for n in frontiers], "",
        "## The runtime flown", "",
        f"The DT runtime's settings (`{_rel(planners_config) if planners_config else 'config/planners.yaml'}`, "
        "section `dt`), the safety gate's and the fallback's (`config/sim.yaml`, `episode`):", "",
        "```json", json.dumps({"dt": to_dict(pcfg.dt), "gate": to_dict(sim.episode.gate),
                               "fallback": to_dict(sim.episode.fallback)}, indent=1), "```", "",
        "## Camera sensing", "", f"Reproduce: `{res['camera']['command']}`", "",
        *_table_body(res["camera"], ["grid", "random"], order_cam),
        "Over all episodes, failed ones included (progress: share of the start–goal distance closed; time within "
        "0.5 m: share of the flight time the vehicle centre spent within 0.5 m of an obstacle surface). Then the "
        "shares of plan steps by what flew: own plan: the planner's first plan for the observation as sensed, "
        "unmodified (for the DT: no restart, symmetric copy or guided target); no plan: the "
        "fallback flew; gate refused: of those, the steps where the planner returned a plan and the gate refused it; "
        "restart, symmetric copy: the DT runtime's retries (D25, D23); guided: the DT was shown a "
        "target turned round a blocked straight way (D35):", "",
        *_progress_md(res["camera"], order_cam), "",
        "## Oracle sensing (ground-truth window), for comparison", "",
        "The ground-truth window fills obstacles solid and shows sides the camera never sees, so it counts several "
        "times the cells of a camera window (D41); a model trained on camera windows reads the same RTG differently "
        "here. The table below is that model on other inputs, not an oracle-trained one.",
        "", f"Reproduce: `{res['oracle']['command']}`", "", *_claims_md(claims["oracle"]), "",
        *_table_body(res["oracle"], ["grid", "random"], order),
        "## RTG changed mid-flight", "",
        f"`flightstack eval --planners dt --rtg-switch {t_sw:g}:{r0:g}:{r1:g} --suite both --episodes 1 "
        f"--seed {HELD_OUT_SEED} --sensing camera --model {_rel(model_dir)}{pc} --out {runs / 'switch'}`", "",
        *[f"![{n}]({fig_dir.name}/{n})" for n in figs["switch"] if "rtg-switch" in n], "",
        "## Flights (camera sensing)", "", *[f"![{n}]({fig_dir.name}/{n})" for n in figs["camera"]], "",
        "## Planner step time", "", "`flightstack bench planner` (one thread, median over 60 steps): `dt_step_ms` "
        f"(encoder + DT forward) {bench['dt_step_ms']:g} ms; the whole plan step (`plan_step_ms`: the networks, the "
        f"quintic, the guide's path and the gate) {bench['plan_step_ms']:g} ms against the 5 ms target "
        f"({'met' if bench['plan_step_ms'] <= 5 else 'missed'}).", "",
        "```json", json.dumps(bench, indent=1), "```", "",
        "## Training", "", f"Loss curves (validation on worlds held out from training): "
        f"![ae]({fig_dir.name}/loss_autoencoder.png) ![dt]({fig_dir.name}/loss_dt.png)", "",
        "```json", json.dumps(card.get("training", {}), indent=1), "```", "",
    ]
    out_md.write_text("\n".join(lines))
    evaluation = {"seeds": [HELD_OUT_SEED, HELD_OUT_SEED + episodes - 1], "command": report_cmd, "claims": claims,
                  "summary": {s: res[s]["summary"] for s in ("camera", "oracle")}, "bench": bench}
    name = "evaluation.json" if dynamics is None else f"evaluation-{Path(dynamics).stem}.json"
    (model_dir / name).write_text(json.dumps(evaluation, indent=1))
    if readme is not None:
        write_readme_block(readme, readme_block(evaluation, report_cmd))
    return {"claims": claims, "wall_s": round(wall, 1), "display": [display_name(o) for o in order]}
