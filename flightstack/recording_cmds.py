"""The flight recorder on the command line: ``--record`` / ``--rerun`` on ``run`` and ``sim``, ``flightstack
replay`` and ``flightstack bench replay``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from flightstack.usage import UsageError, check_out_dir, check_out_file


def add_record_flags(p: argparse.ArgumentParser, by_default: bool) -> None:
    where = ("default: a new file in the config's recorder.folder, rotated under recorder.max_folder_mb"
             if by_default else "default: none")
    p.add_argument("--record", default=None, metavar="FILE.mcap",
                   help=f"record the flight (MCAP: depth, state, plans, setpoints, decisions; {where})")
    if by_default:
        p.add_argument("--no-record", action="store_true", help="fly without the flight recorder")
    p.add_argument("--rerun", default=None, metavar="FILE.rrd",
                   help="also log the flight for the rerun viewer (point cloud, map, plans, path, RTG, modes)")


def open_recorders(args: argparse.Namespace, rcfg: Any, by_default: bool) -> tuple[Any, ...]:
    """The recorders the flags ask for, started (the application closes them)."""
    from recorder.folder import new_recording_path, rotate
    from recorder.writer import Recorder

    sinks: list[Any] = []
    path = None
    if args.record is not None:
        path = check_out_file(args.record, ".mcap", "--record")
    elif by_default and not getattr(args, "no_record", False):
        folder = Path(rcfg.folder)
        check_out_dir(folder, "recorder.folder")
        folder.mkdir(parents=True, exist_ok=True)
        for gone in rotate(folder, rcfg):
            print(f"recorder: deleted {gone} (recorder.max_folder_mb {rcfg.max_folder_mb:g})", file=sys.stderr)
        path = new_recording_path(folder)
    if path is not None:
        sinks.append(Recorder(path, rcfg).start())
        print(f"recording: {path}", file=sys.stderr)
    if args.rerun is not None:
        from viz.rerun_sink import RerunSink

        sinks.append(RerunSink(check_out_file(args.rerun, ".rrd", "--rerun")))
    return tuple(sinks)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    from flightstack.replay import MODES

    rp = sub.add_parser("replay", help="replay a flight recording through the onboard cores (map, planner, gate); "
                                       "compare: check every plan against the recorded one")
    rp.add_argument("file", metavar="FILE",
                    help="a flightstack recording (.mcap), or a RealSense recording (.bag / .db3) with --pose")
    rp.add_argument("--mode", default="compare", choices=MODES,
                    help="compare: every plan against the recorded one, a diff and exit 1 where any differs; "
                         "open-loop: replan and judge, no comparison")
    rp.add_argument("--out", default="runs/replay", metavar="DIR", help="replay.json and replay.md go here")
    rp.add_argument("--rerun", default=None, metavar="FILE.rrd", help="log the replay for the rerun viewer")
    rp.add_argument("--model", default=None, metavar="DIR", help="plan with this DT model instead of the recorded")
    rp.add_argument("--onboard-config", default=None, metavar="YAML",
                    help="replay with this application config instead of the recorded one")
    rp.add_argument("--planners-config", default=None, metavar="YAML",
                    help="replay with this planners config instead of the recorded one")
    rp.add_argument("--rtg", type=float, default=None, metavar="R",
                    help="replay every step with this RTG instead of the recorded (what the model does with it)")
    rp.add_argument("--pose", default=None, metavar="fixed|FILE.csv|FILE.mcap",
                    help="RealSense recordings: where the camera was (fixed: a bench recording at the origin; a "
                         "CSV of poses; or a flightstack recording's vehicle state)")


def cmd_replay(args: argparse.Namespace) -> int:
    from recorder.reader import RecordingError

    src = Path(args.file)
    out = Path(args.out)
    check_out_dir(out)
    view = None
    if src.suffix in (".bag", ".db3"):
        from flightstack.replay_foreign import cmd_replay_foreign

        return cmd_replay_foreign(args)
    if args.pose is not None:
        raise UsageError("--pose: only for RealSense recordings (.bag / .db3); an MCAP brings its own poses")
    from flightstack.replay import render_report, replay_file, write_outputs

    if args.rerun is not None:
        from viz.rerun_sink import RerunSink

        view = RerunSink(check_out_file(args.rerun, ".rrd", "--rerun"))
    command = " ".join(["flightstack", *args.argv])
    try:
        res = replay_file(src, args.mode, args.model, args.onboard_config, args.planners_config, view, args.rtg)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    finally:
        if view is not None:
            view.close()
    write_outputs(res, out, command)
    print(render_report(res, command), end="")
    print(f"report: {out / 'replay.md'}\nsummary: {out / 'replay.json'}")
    if args.rerun:
        print(f"rerun: {args.rerun}")
    return 0 if res.ok else 1


def bench_replay(seconds: float = 20.0) -> dict[str, Any]:
    """``flightstack bench replay``: a short simulated flight is recorded, then replayed in compare mode; the
    replay's speed against the flight's real time."""
    import tempfile

    from flightstack.reliability import record_short_flight
    from flightstack.replay import replay_file

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        record_short_flight(path)
        res = replay_file(path, "compare")
    s = res.summary()
    return {"what": "replay of a recorded simulated flight (grid world 1000 cut to 16 m, camera) in compare mode",
            "flight_s": s["flight_s"], "replay_wall_s": s["replay_wall_s"], "speedup_x": s["speedup_x"],
            "target_x": 10.0, "met": bool(s["speedup_x"] and s["speedup_x"] >= 10.0), "steps": s["steps"],
            "frames_fused": s["frames_fused"], "identical_steps": s["identical_steps"]}


def print_json(obj: Any) -> None:
    print(json.dumps(obj, indent=2))
