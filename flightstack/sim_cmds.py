"""`flightstack fit-dynamics`: fit the simulated vehicle's thrust response and drag to a flight log."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from flightstack.usage import UsageError, check_out_dir


def add_parsers(sub: argparse._SubParsersAction) -> None:
    fd = sub.add_parser("fit-dynamics", help="fit the sim's thrust lag, delay and drag to a flight log; write a "
                                             "dynamics preset")
    fd.add_argument("log", metavar="LOG", help="a PX4 ULog (.ulg) or a flightstack flight log (.npz, sim/logs.py)")
    fd.add_argument("--base", default="px4_sih", metavar="NAME|PATH",
                    help="preset whose controller gains and limits the fit keeps (default: px4_sih)")
    fd.add_argument("--out", default=None, metavar="YAML",
                    help="write the fitted preset here, e.g. config/dynamics/mine.yaml (then fly it: "
                         "--dynamics mine)")
    fd.add_argument("--force", action="store_true", help="with --out: overwrite an existing file")


def cmd_fit_dynamics(args: argparse.Namespace) -> int:
    from core.config import ConfigError
    from sim.fit import fit_dynamics, preset_yaml
    from sim.logs import LogError, read_log
    from sim.presets import load_preset

    out = Path(args.out) if args.out else None
    if out is not None:
        if out.suffix not in (".yaml", ".yml"):
            raise UsageError(f"--out {out}: a preset is a .yaml file")
        if out.exists() and not args.force:
            raise UsageError(f"--out {out}: exists (add --force to overwrite it)")
        if out.exists() and not out.is_file():
            raise UsageError(f"--out {out}: exists and is not a file")
        check_out_dir(out.parent if str(out.parent) else Path("."), "--out")
    try:
        base_preset = load_preset(args.base)
    except ConfigError as exc:
        raise UsageError(f"--base: {exc}") from None
    try:
        fit = fit_dynamics(read_log(args.log), base_preset.dynamics)
    except LogError as exc:
        raise UsageError(f"LOG: {exc}") from None
    report = {"log": str(args.log), "base": str(args.base), **fit.report}
    if out is not None:
        f = fit.report["fitted"]
        out.parent.mkdir(parents=True, exist_ok=True)  # checked writable above, made only once the fit is done
        out.write_text(preset_yaml(fit.cfg, (
            f"Fitted by `flightstack fit-dynamics {args.log} --base {args.base}`: tau_s {f['tau_s']}, delay_s "
            f"{f['delay_s']}, drag_per_s {f['drag_per_s']}\nfrom {fit.report['duration_s']} s of log; the "
            f"controller gains and limits are {args.base}'s. Velocity RMS of the fit against the log: "
            f"{fit.report['fit_vs_log']['vel_rms_m_s']} m/s. The setpoints feed the fitted drag forward with "
            f"{args.base}'s lead."), base_preset.setpoints))
        report["preset"] = str(out)
    print(json.dumps(report, indent=2))
    return 0


def cmd_sim_mavlink(args: argparse.Namespace, dt, sim, command: str, model: str | None) -> int:
    """`flightstack sim`: the onboard application over MAVLink against the simulated PX4 (or ``--vehicle``);
    ``dt``, ``sim``, ``command`` and ``model`` are the command line's, checked and resolved by flightstack.eval_cmds."""
    import dataclasses

    from flightstack.onboard_config import load_onboard_config
    from flightstack.sim_flight import fly_over_mavlink
    from learning.settings import load_perception_config
    from sim.world import World
    from sim.worlds import make_world

    if dt.rtg_switch and args.vehicle is not None:
        raise UsageError("--rtg-switch: with --vehicle, switch FS_RTG from your ground station (the switch is sent "
                         "on the simulated PX4's ground-station link)")
    if args.sensing == "oracle":
        raise UsageError("--sensing oracle: the onboard stack sees through its camera; add --fast for the oracle")
    out = Path(args.out)
    check_out_dir(out)
    cfg = load_onboard_config(args.onboard_config)
    ep = sim.episode
    cfg = dataclasses.replace(
        cfg, observation=sim.observation, gate=ep.gate, fallback=ep.fallback, setpoints=ep.setpoints,
        planner=dataclasses.replace(cfg.planner, planner=args.planner, rtg=dt.rtgs[0] if dt.rtgs else None,
                                    model=str(dt.model_dir) if dt.model_dir else cfg.planner.model,
                                    planners_config=args.planners_config or cfg.planner.planners_config),
        mission=dataclasses.replace(cfg.mission, goal_tolerance_m=ep.goal_tolerance_m, time_limit_s=ep.time_limit_s,
                                    stray_limit_m=ep.stray_limit_m))
    perc = load_perception_config()
    world = World(make_world(args.suite, args.seed, sim.worlds))
    from flightstack.sim_faults import parse_fault

    try:
        faults = tuple(parse_fault(f) for f in args.fault)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if faults and args.vehicle is not None:
        raise UsageError("--fault: faults are injected into the simulated PX4; leave out --vehicle")
    out.mkdir(parents=True, exist_ok=True)
    from flightstack.recording_cmds import open_recorders

    recorders = open_recorders(args, cfg.recorder, by_default=False)
    result = fly_over_mavlink(world, cfg, sim.dynamics, perc.sim_camera, perc.mount, ep.vehicle_radius_m,
                              args.vehicle, args.seed, progress=not args.quiet, faults=faults, recorders=recorders,
                              rtg_switch=dt.rtg_switch)
    summary = dict(result.summary)
    files = {"summary": str(out / "summary.json"), "flight": str(out / "flight.json"),
             "plot": str(out / f"{args.suite}-{args.seed}.png")}
    summary.update(planner=args.planner, rtg=result.report.rtg[0][1] if result.report.rtg else None,
                   model=model, suite=args.suite, seed=args.seed, dynamics=args.dynamics or "the sim YAML's",
                   command=command, files=files, recordings=result.report.recordings,
                   recorder_errors=result.report.recorder_errors)
    (out / "flight.json").write_text(json.dumps({"world": world.spec.to_json(), "t": result.monitor.t,
                                                 "pos": result.monitor.pos, "collision": result.monitor.collision,
                                                 "plan_ms": result.report.plan_ms}) + "\n")
    _plot_flight(world, result.monitor.pos, Path(files["plot"]), f"{args.planner} over MAVLink, "
                 f"{args.suite} {args.seed}: {summary['outcome']}")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    shown = {k: v for k, v in summary.items() if k not in ("files", "command", "vehicle_transitions", "rtg_history")}
    print(json.dumps(shown, indent=2, default=str))
    for name, path in files.items():
        print(f"{name}: {path}")
    return 0  # the job ran; how the flight ended is in its summary


def _plot_flight(world, pos: list, path: Path, title: str) -> None:
    """Top view of the world with the flown path (north up, east right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from learning.evalreport import draw_world

    p = np.asarray(pos) if pos else world.start[None]
    fig, ax = plt.subplots(figsize=(7, 7))
    lo = np.minimum(p[:, :2].min(axis=0), np.minimum(world.start, world.goal)[:2]) - 3.0
    hi = np.maximum(p[:, :2].max(axis=0), np.maximum(world.start, world.goal)[:2]) + 3.0
    draw_world(ax, world, lo, hi)
    ax.plot(p[:, 1], p[:, 0], "-", color="tab:blue", lw=2, label="flown (truth)")
    ax.legend(loc="upper right")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cmd_run(args: argparse.Namespace) -> int:
    """`flightstack run`: the onboard application in the foreground (systemd starts it at boot)."""
    import logging

    from flightstack.app import run_app
    from flightstack.onboard_config import load_onboard_config, load_onboard_perception, repo_path

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    cfg = load_onboard_config(args.config)
    frames = None
    if cfg.camera.source == "realsense":
        from perception.realsense import RealSenseSource

        perc = load_onboard_perception(repo_path(cfg.camera.perception_config))
        try:
            frames = RealSenseSource(perc.realsense, path=cfg.camera.recording)
            frames.start()
        except Exception as exc:  # no camera, a bad recording: say which and stop before touching the vehicle
            raise UsageError(f"camera: {exc}") from None
    elif cfg.camera.source != "none":
        raise UsageError(f"camera.source: {cfg.camera.source!r} is neither realsense nor none")
    from flightstack.recording_cmds import open_recorders

    report = run_app(cfg, frames, open_recorders(args, cfg.recorder, by_default=True))
    print(json.dumps({"outcome": report.outcome, "error": report.error, "recordings": report.recordings,
                      "transitions": [t.to_json() for t in report.transitions]}, indent=2, default=str))
    return 0 if report.outcome in ("goal", "stopped", "aborted", "time_limit") else 1


def cmd_reliability(args: argparse.Namespace) -> int:
    """`flightstack reliability`: every fault against the simulated PX4, then the report."""
    from flightstack.reliability import write_reliability

    out = Path(args.out)
    if out.suffix != ".md":
        raise UsageError(f"--out {out}: the report is a Markdown file; give a path ending in .md")
    if args.bad_episodes < 1:
        raise UsageError(f"--bad-episodes: must be at least 1, got {args.bad_episodes}")
    check_out_dir(out.parent if str(out.parent) else Path("."), "--out")
    report = write_reliability(out, args.planner, args.bad_episodes, " ".join(["flightstack", *args.argv]))
    print(json.dumps(report["summary"], indent=2))
    print(f"report: {out}")
    return 0 if report["summary"]["all_held"] else 1
