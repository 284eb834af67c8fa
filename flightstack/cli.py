"""The `flightstack` command line. Bad input is one line on stderr naming the problem, exit code 2."""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path
from typing import Any, NoReturn

# One BLAS/OpenMP thread per process, set before numpy loads: the planners' small solves get ~10x slower with
# threads fighting for 2 cores, and evaluation parallelizes over processes instead. Worker processes inherit it.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from core.config import ConfigError  # noqa: E402
from flightstack.usage import UsageError, check_out_dir, parse_rtg_switch, parse_rtgs, parse_speeds  # noqa: E402

EXIT_USAGE = 2
REPO = Path(__file__).resolve().parent.parent
RESULTS_ROWS = 6
"""`flightstack results`' default DT rows: this many RTG values, evenly from the card's safe end to its efficient
end (enough for a rank trend)."""
RESULTS_SWITCH_S = 15.0
"""`flightstack results`' default switch: from the safe end to the efficient end this long after the start."""
SWITCH_HELP = "fly RTG R0 until T s after the start, then R1"


class _Help(argparse.HelpFormatter):
    """Every flag's help ends with its default, unless the help already names it or there is none to name."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (not action.option_strings or action.default in (None, False, argparse.SUPPRESS)
                or "default" in text):
            return text
        return f"{text} (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        # argparse prints the whole usage block; one line that names the problem is easier to act on.
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _add_dt_flags(p: argparse.ArgumentParser, rtg_metavar: str, rtg_help: str, switch_help: str,
                  rtg_default: str | None = None, switch_default: str | None = None) -> None:
    """--rtg, --rtg-switch and --model, spelled and parsed the same in sim, eval and results."""
    p.add_argument("--rtg", default=rtg_default, metavar=rtg_metavar, help=rtg_help)
    p.add_argument("--rtg-switch", default=switch_default, metavar="T:R0:R1", help=switch_help)
    p.add_argument("--model", default=None, metavar="DIR", help="DT model directory (default: models/dt-default)")


def _add_flight_flags(p: argparse.ArgumentParser, sensing: tuple[str, ...], default_sensing: str | None = "oracle"
                      ) -> None:
    """--sensing, --sim-config, --dynamics and --planners-config, the same in sim and eval."""
    p.add_argument("--sensing", default=default_sensing, choices=sensing,
                   help="oracle: the ground-truth window; camera: the simulated D455 through onboard perception"
                        + ("" if default_sensing else " (default: camera; --fast: oracle)"))
    p.add_argument("--sim-config", default=None, metavar="YAML", help="sim YAML (default: config/sim.yaml)")
    p.add_argument("--dynamics", default=None, metavar="NAME|YAML",
                   help="the vehicle: a preset in config/dynamics (ideal, px4_sih) or a YAML with a dynamics: "
                        "section (default: the sim YAML's dynamics)")
    p.add_argument("--planners-config", default=None, metavar="YAML",
                   help="planners YAML (default: config/planners.yaml)")


def build_parser() -> argparse.ArgumentParser:
    from flightstack.usage import SENSING_NAMES, SUITES
    from planner.registry import PLANNER_NAMES

    planners = ", ".join(PLANNER_NAMES)
    p = _Parser(prog="flightstack", description="DT local planner: simulation, evaluation and the onboard stack.")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)

    ev = sub.add_parser("eval", help="fly planners in simulated worlds and write the paper's tables")
    ev.add_argument("--planners", default="medial,ego,safe-ego,vigo", metavar="P,Q,...",
                    help=f"comma-separated planners, from: {planners}")
    ev.add_argument("--suite", default="both", help=f"world suite: {', '.join(SUITES)}, both, or comma-separated")
    ev.add_argument("--episodes", type=int, default=5, metavar="N", help="worlds per suite (world i from seed + i)")
    ev.add_argument("--seed", type=int, default=1000, metavar="S", help="seed of the first world of each suite")
    ev.add_argument("--out", required=True, metavar="DIR", help="output directory (required)")
    ev.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                    help="worker processes (default: all cores)")
    _add_flight_flags(ev, SENSING_NAMES)
    _add_dt_flags(ev, "A,B,...", "with dt: comma-separated RTG values, one DT row each "
                                 "(default: the model card's default)",
                  f"with dt: {SWITCH_HELP}, e.g. 15:9.5:16.5 (one DT row; adds plots/rtg-switch-*.png)")
    ev.add_argument("--straight-speeds", default=None, metavar="A,B,...",
                    help="with straight: one row per cruise speed (m/s) instead of the configured one")
    ev.add_argument("--resume", action="store_true",
                    help="read back the episodes --out already holds from the same settings and model, fly the rest")
    ev.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")

    from flightstack import config_cmd, recording_cmds, sim_cmds, vehicle_cmd

    sm = sub.add_parser("sim", help="the main job: one simulated flight of the onboard stack over MAVLink (or "
                                    "--fast: the in-process loop), its summary.json and plot")
    sm.add_argument("--planner", default="dt", choices=PLANNER_NAMES, help="dt (the shipped model) or an expert")
    sm.add_argument("--suite", default="grid", choices=SUITES, help="world suite")
    sm.add_argument("--seed", type=int, default=1000, metavar="S", help="world seed")
    _add_dt_flags(sm, "R", "with dt: the RTG to fly (default: the model card's default)",
                  f"with dt: {SWITCH_HELP}, e.g. 15:9.5:16.5 (adds plots/rtg-switch-*.png)")
    _add_flight_flags(sm, SENSING_NAMES, None)
    sm.add_argument("--out", default="runs/sim", metavar="DIR", help="output directory")
    sm.add_argument("--fast", action="store_true",
                    help="fly the in-process loop of `flightstack eval` (faster than real time) instead of the onboard "
                         "application over MAVLink")
    sm.add_argument("--vehicle", default=None, metavar="URL",
                    help="fly an external MAVLink vehicle (e.g. udpin://0.0.0.0:14540: `flightstack vehicle`, a PX4 "
                         "SITL) instead of starting the simulated PX4")
    sm.add_argument("--onboard-config", default=None, metavar="YAML",
                    help="the application's config (default: config/onboard.yaml)")
    sm.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    recording_cmds.add_record_flags(sm, by_default=False)
    sm.add_argument("--fault", action="append", default=[], metavar="NAME@T",
                    help="inject a fault T s after the start (repeatable): camera-stall, camera-drop, "
                         "telemetry-stall, planner-crash, planner-nan, planner-bad, loop-hang, offboard-reject, "
                         "geofence-breach, rc-loss, gps-degrade, sigterm; summary.json says what the stack did")

    rl = sub.add_parser("reliability", help="fly every fault against the simulated PX4 and write the report "
                                            "(docs/reliability.md)")
    rl.add_argument("--out", default="runs/reliability.md", metavar="MD", help="the report (a .md file)")
    rl.add_argument("--planner", default="dt", choices=PLANNER_NAMES)
    rl.add_argument("--bad-episodes", type=int, default=10, metavar="N",
                    help="worlds planner-bad is flown in (its zero-collision bar)")

    rn = sub.add_parser("run", help="the onboard application: connect to PX4, serve QGroundControl, fly the mission")
    rn.add_argument("--config", default=None, metavar="YAML", help="default: config/onboard.yaml")
    rn.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    recording_cmds.add_record_flags(rn, by_default=True)

    from flightstack.learn_cmds import add_parsers

    add_parsers(sub)
    sim_cmds.add_parsers(sub)
    vehicle_cmd.add_parser(sub)
    config_cmd.add_parser(sub)
    recording_cmds.add_parsers(sub)

    rs = sub.add_parser("results", help="held-out evaluation of the DT beside the experts -> runs/results/report.md")
    _add_dt_flags(rs, "A,B,...", "comma-separated RTG values, at least two (>= 5 for the trend; default: "
                                 f"{RESULTS_ROWS} values from the card's safe end to its efficient end)",
                  f"the mid-flight switch run: {SWITCH_HELP} (default: {RESULTS_SWITCH_S:g}:safe end:efficient end)")
    rs.add_argument("--episodes", type=int, default=10, metavar="N", help="held-out worlds per suite")
    rs.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                    help="worker processes (default: all cores)")
    rs.add_argument("--runs", default="runs/results", metavar="DIR", help="where the evaluation runs go")
    rs.add_argument("--out", default="runs/results/report.md", metavar="FILE.md",
                    help="the report (Markdown; figures beside it in <stem>/), e.g. docs/results.md")
    rs.add_argument("--planners-config", default=None, metavar="YAML",
                    help="planners YAML for every flight (default: config/planners.yaml); named in the report")
    rs.add_argument("--dynamics", default=None, metavar="NAME|YAML",
                    help="the vehicle every flight flies: a preset in config/dynamics or a YAML with a dynamics: "
                         "section (default: config/sim.yaml's)")
    rs.add_argument("--resume", action="store_true",
                    help="read back the episodes --runs already holds from the same settings and model, fly the rest")
    rs.add_argument("--readme", default=None, metavar="FILE.md",
                    help="also rewrite the shipped-model block of this README from the figures, e.g. README.md")

    bn = sub.add_parser("bench", help="speed figures as JSON")
    bn.add_argument("what", choices=["planner", "experts", "perception", "startup", "replay"],
                    help="planner: the DT's whole plan step and its networks (onnxruntime vs torch); experts: each "
                         "expert's plan step; perception: the depth -> map chain; startup: the onboard application "
                         "from a cold interpreter to ready (time, peak RSS); replay: a recorded flight replayed in "
                         "compare mode against its real time")
    bn.add_argument("--steps", type=int, default=60, help="samples per figure")
    bn.add_argument("--model", default=None, help="bench planner: model directory (default models/dt-default)")
    return p


def _command(args: argparse.Namespace) -> str:
    """The command line as typed, for the files a run writes."""
    return "flightstack " + " ".join(shlex.quote(a) for a in getattr(args, "argv", sys.argv[1:]))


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
                       command=_command(args), progress=not args.no_progress, dt=dt, straight_speeds=speeds,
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
        "command": _command(args),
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
        return cmd_sim_mavlink(args, dt, _sim_config(args), _command(args),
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
                       command=_command(args), progress=False, dt=dt)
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


def main(argv: list[str] | None = None) -> int:
    from flightstack.config_cmd import cmd_config
    from flightstack.learn_cmds import cmd_collect, cmd_train
    from flightstack.sim_cmds import cmd_fit_dynamics
    from flightstack.vehicle_cmd import cmd_vehicle

    os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    from flightstack.recording_cmds import cmd_replay
    from flightstack.sim_cmds import cmd_reliability, cmd_run

    handlers = {"eval": cmd_eval, "sim": cmd_sim, "run": cmd_run, "bench": cmd_bench, "collect": cmd_collect,
                "train": cmd_train, "results": cmd_results, "fit-dynamics": cmd_fit_dynamics, "vehicle": cmd_vehicle,
                "config": cmd_config, "reliability": cmd_reliability,
                "replay": cmd_replay}
    try:
        return handlers[args.cmd](args)
    except (UsageError, ConfigError) as exc:
        print(f"flightstack {args.cmd}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
