"""The handlers of `flightstack eval`, `sim`, `results` and `bench` and what they share: the checks of their
flags (planners, suites, the DT's RTG flags and model, the vehicle preset) and the files they name. The parser and
the dispatch are `flightstack/cli.py`'s."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from flightstack.usage import UsageError, check_out_dir, command_line, parse_rtg_switch, parse_rtgs, parse_speeds

REPO = Path(__file__).resolve().parent.parent
RESULTS_ROWS = 6
"""`flightstack results`' default DT rows: this many RTG values, evenly from the card's safe end to its efficient
end (enough for a rank trend)."""
RESULTS_SWITCH_S = 15.0
"""`flightstack results`' default switch: from the safe end to the efficient end this long after the start."""


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _shown(path: Path | str) -> str:
    """A path as files and messages name it: relative to the repository when inside it."""
    p = Path(path).resolve()
    return str(p.relative_to(REPO)) if p.is_relative_to(REPO) else str(p)


def _check_model(model: str | None, hint: str = "") -> Path:
    from learning.planners import DEFAULT_MODEL
    from planner.dt.card import CardError, load_card

    path = Path(model) if model else DEFAULT_MODEL
    try:
        load_card(path)
    except CardError as exc:
        raise UsageError(f"--model: {exc}{hint}") from None
    return path


def _validate_eval(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    from learning.planners import PLANNER_NAMES, SENSING_NAMES
    from sim.worlds import SUITES

    planners = _csv(args.planners)
    if not planners:
        raise UsageError("--planners: give at least one planner")
    for name in planners:
        if name not in PLANNER_NAMES:
            raise UsageError(f"--planners: unknown planner {name!r} (choose from {', '.join(PLANNER_NAMES)})")
    if len(set(planners)) != len(planners):
        raise UsageError("--planners: a planner is named twice")
    names = [s.strip() for s in args.suite.split(",") if s.strip()]
    suites = list(SUITES) if names == ["both"] else names
    bad = [s for s in suites if s not in SUITES]
    if not suites or bad:
        raise UsageError(f"--suite: unknown suite {(bad or [args.suite])[0]!r} (choose from grid, random, both, "
                         "or a comma-separated list)")
    if len(set(suites)) != len(suites):
        raise UsageError("--suite: a suite is named twice")
    if args.episodes < 1:
        raise UsageError(f"--episodes: must be at least 1, got {args.episodes}")
    if args.workers < 1:
        raise UsageError(f"--workers: must be at least 1, got {args.workers}")
    if args.sensing not in SENSING_NAMES:  # argparse checks it too; this covers a Namespace built in code
        raise UsageError(f"--sensing: unknown sensing {args.sensing!r} (choose from {', '.join(SENSING_NAMES)})")
    return planners, suites


def _dt_options(args: argparse.Namespace, planners: list[str], one_rtg: bool = False, hint: str = ""):  # -> DTOptions
    """--rtg, --rtg-switch and --model as DTOptions; ``one_rtg``: the command flies a single RTG (sim)."""
    from learning.evaluation import DTOptions

    if "dt" not in planners:
        where = "--planner dt" if one_rtg else "add dt to --planners"
        for flag in ("rtg", "model", "rtg_switch"):
            if getattr(args, flag) is not None:
                raise UsageError(f"--{flag.replace('_', '-')}: only applies to the dt planner ({where})")
        return DTOptions()
    rtgs = () if args.rtg is None else parse_rtgs(args.rtg, max_count=1 if one_rtg else None)
    switch = None
    if args.rtg_switch is not None:
        t, r0, r1 = parse_rtg_switch(args.rtg_switch)
        if rtgs:
            raise UsageError("--rtg-switch: T:R0:R1 sets the starting RTG (R0) itself; leave out --rtg")
        rtgs, switch = (r0,), (t, r1)
    return DTOptions(rtgs, str(_check_model(args.model, hint)), switch)


def _sim_config(args: argparse.Namespace):
    """The sim YAML, its vehicle (and what the setpoints feed forward for it) replaced by ``--dynamics``."""
    import dataclasses

    from learning.settings import load_sim_config
    from sim.presets import load_preset

    sim = load_sim_config(getattr(args, "sim_config", None))  # results flies config/sim.yaml's
    if args.dynamics is None:
        return sim
    try:
        preset = load_preset(args.dynamics)
        episode = dataclasses.replace(sim.episode, setpoints=preset.setpoints)
        return dataclasses.replace(sim, dynamics=preset.dynamics, episode=episode)
    except FileNotFoundError as exc:
        raise UsageError(f"--dynamics: {exc}") from None


def cmd_eval(args: argparse.Namespace) -> int:
    from learning.evaluation import run_eval
    from learning.planners import load_planners_config

    planners, suites = _validate_eval(args)
    dt = _dt_options(args, planners)
    sim = _sim_config(args)
    pcfg = load_planners_config(args.planners_config)
    out = Path(args.out)
    check_out_dir(out)
    speeds = () if args.straight_speeds is None else parse_speeds(args.straight_speeds)
    if speeds and "straight" not in planners:
        raise UsageError("--straight-speeds: only applies to the straight baseline (add straight to --planners)")
    results = run_eval(planners, suites, args.episodes, args.seed, out, args.workers, args.sensing, sim, pcfg,
                       command=command_line(args), progress=not args.no_progress, dt=dt, straight_speeds=speeds,
                       resume=args.resume)
    print((out / "table.md").read_text())
    for name, path in (("results", "results.json"), ("table", "table.md"), ("episodes", "episodes"),
                       ("plots", "plots")):
        print(f"{name}: {out / path}")
    return 0 if results["complete"] else 1


def _sim_summary(args: argparse.Namespace, results: dict[str, Any], out: Path, dt) -> dict[str, Any]:
    """summary.json of `flightstack sim`: how the flight ended, its figures, what flew it and every file written."""
    ep = next(e for e in results["episodes"] if e["planner"] == args.planner and not e["reference"])
    plots = [out / "plots" / f"{args.suite}-{args.seed}.png"]
    switch = None
    if dt.rtg_switch:
        plots.append(out / "plots" / f"rtg-switch-{args.suite}-{args.seed}.png")
        switch = {"at_s": dt.rtg_switch[0], "from": dt.rtgs[0], "to": dt.rtg_switch[1]}
    return {
        "outcome": ep["outcome"], "goal_reached": ep["success"],
        "collisions": int(ep["collided"]),  # a flight ends at its first collision
        "flight_time_s": ep["flight_time_s"], "path_length_m": ep["flight_dist_m"],
        "avg_vel_m_s": ep["avg_vel_m_s"], "min_clearance_m": ep["min_clearance_m"], "obs_count": ep["obs_count"],
        "plan_ms_mean": ep["plan_ms_mean"], "realtime_factor": ep["realtime_factor"],
        "planner": ep["label"], "rtg": ep["rtg"], "rtg_switch": switch,
        "model": _shown(dt.model_dir) if dt.model_dir else None,
        "suite": args.suite, "seed": args.seed, "sensing": args.sensing, "dynamics": args.dynamics or "the sim YAML's",
        "command": command_line(args),
        "files": {"summary": str(out / "summary.json"), "results": str(out / "results.json"),
                  "table": str(out / "table.md"),
                  "episode": str(out / ep["episode_file"]),
                  # grid worlds also fly medial as the DTW reference when it is not the planner flown
                  "reference_episodes": [str(out / e["episode_file"]) for e in results["episodes"] if e["reference"]],
                  "plots": [str(p) for p in plots if p.exists()]},
    }


def cmd_sim(args: argparse.Namespace) -> int:
    if not args.fast:
        from flightstack.sim_cmds import cmd_sim_mavlink

        dt = _dt_options(args, [args.planner], one_rtg=True, hint=" (or fly an expert: --planner medial)")
        return cmd_sim_mavlink(args, dt, _sim_config(args), command_line(args),
                               _shown(dt.model_dir) if dt.model_dir else None)
    if args.vehicle is not None:
        raise UsageError("--vehicle: the in-process loop (--fast) flies no MAVLink vehicle; leave out --fast")
    if args.record is not None or args.rerun is not None:
        raise UsageError("--record/--rerun: the flight recorder records the onboard application; leave out --fast")
    from learning.evaluation import run_eval
    from learning.planners import load_planners_config

    args.sensing = args.sensing or "oracle"
    dt = _dt_options(args, [args.planner], one_rtg=True, hint=" (or fly an expert: --planner medial)")
    sim = _sim_config(args)
    pcfg = load_planners_config(args.planners_config)
    out = Path(args.out)
    check_out_dir(out)
    results = run_eval([args.planner], [args.suite], 1, args.seed, out, 1, args.sensing, sim, pcfg,
                       command=command_line(args), progress=False, dt=dt)
    summary = _sim_summary(args, results, out, dt)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k not in ("files", "command")}, indent=2))
    files = summary["files"]
    for name in ("summary", "results", "table", "episode"):
        print(f"{name}: {files[name]}")
    for path in files["reference_episodes"]:
        print(f"reference episode: {path}")
    for path in files["plots"]:
        print(f"plot: {path}")
    return 0  # the job ran; how the flight ended is in its summary (a failed flight is a result, not an error)


def cmd_results(args: argparse.Namespace) -> int:
    import numpy as np

    from learning.planners import load_planners_config
    from learning.results import build_report
    from planner.dt.card import load_card

    model = _check_model(args.model)
    knob = load_card(model, check_graphs=False).rtg_knob
    ends = np.linspace(knob.safe, knob.efficient, RESULTS_ROWS)
    rtgs = (tuple(sorted(parse_rtgs(args.rtg, min_count=2))) if args.rtg is not None
            else tuple(round(float(r), 4) for r in ends))
    switch = (parse_rtg_switch(args.rtg_switch) if args.rtg_switch is not None
              else (RESULTS_SWITCH_S, knob.safe, knob.efficient))
    readme = None if args.readme is None else Path(args.readme)
    if readme is not None and not readme.is_file():
        raise UsageError(f"--readme {readme}: no such file")
    if args.episodes < 1:
        raise UsageError(f"--episodes: must be at least 1, got {args.episodes}")
    if args.workers < 1:
        raise UsageError(f"--workers: must be at least 1, got {args.workers}")
    out, runs = Path(args.out), Path(args.runs)
    if out.suffix != ".md":
        raise UsageError(f"--out {out}: the report is a Markdown file; give a path ending in .md")
    check_out_dir(out.parent)
    check_out_dir(runs, "--runs")
    pc = None if args.planners_config is None else Path(args.planners_config)
    if readme is not None and args.dynamics is not None:
        raise UsageError("--readme: the README's figures are the default vehicle's; leave out --dynamics")
    report = build_report(model, rtgs, args.episodes, args.workers, runs, out, _sim_config(args),
                          load_planners_config(args.planners_config), switch, pc, readme, args.dynamics,
                          resume=args.resume)
    for sensing, claims in report["claims"].items():
        for c in claims:
            print(f"[{sensing}] {'PASS' if c['holds'] else 'FAIL'}  {c['claim']}: {c['measured']}")
    print(f"report: {out}")
    print(f"figures: {out.parent / out.stem}")
    print(f"runs: {runs}")
    if readme is not None:
        print(f"readme: {readme} (its shipped-model block)")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    if args.steps < 1:
        raise UsageError(f"--steps: must be at least 1, got {args.steps}")
    if args.what == "experts":
        from learning.bench import bench_experts

        figures = bench_experts(args.steps)
    elif args.what == "planner":
        from learning.bench import bench_dt
        from learning.planners import DEFAULT_MODEL
        from planner.dt.card import CardError, load_card

        model = args.model or str(DEFAULT_MODEL)
        try:
            load_card(model)
        except CardError as exc:
            raise UsageError(f"--model: {exc}") from None
        figures = bench_dt(model, args.steps)
    elif args.what == "replay":
        from flightstack.recording_cmds import bench_replay

        figures = bench_replay()
    elif args.what == "startup":
        from flightstack.bench_startup import bench_startup

        figures = bench_startup()
    else:
        from perception.bench import bench_perception
        from sim.camera import bench_renderer

        figures = bench_perception(args.steps, render=bench_renderer())
    print(json.dumps(figures, indent=2))
    return 0
