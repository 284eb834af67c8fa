"""The `flightstack` command line. Bad input is one line on stderr naming the problem, exit code 2."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any, NoReturn

# One BLAS/OpenMP thread per process, set before numpy loads: the planners' small solves get ~10x slower with
# threads fighting for 2 cores, and evaluation parallelizes over processes instead. Worker processes inherit it.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from core.config import ConfigError  # noqa: E402
from flightstack.eval_cmds import RESULTS_ROWS, RESULTS_SWITCH_S, cmd_bench, cmd_eval, cmd_results, cmd_sim  # noqa: E402
from flightstack.usage import UsageError  # noqa: E402

EXIT_USAGE = 2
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


def main(argv: list[str] | None = None) -> int:
    from flightstack.config_cmd import cmd_config
    from flightstack.learn_cmds import cmd_collect, cmd_probe, cmd_train
    from flightstack.sim_cmds import cmd_fit_dynamics
    from flightstack.vehicle_cmd import cmd_vehicle

    os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    from flightstack.recording_cmds import cmd_replay
    from flightstack.sim_cmds import cmd_reliability, cmd_run

    handlers = {"eval": cmd_eval, "sim": cmd_sim, "run": cmd_run, "bench": cmd_bench, "collect": cmd_collect,
                "train": cmd_train, "probe": cmd_probe, "results": cmd_results, "fit-dynamics": cmd_fit_dynamics,
                "vehicle": cmd_vehicle, "config": cmd_config, "reliability": cmd_reliability, "replay": cmd_replay}
    try:
        return handlers[args.cmd](args)
    except (UsageError, ConfigError) as exc:
        print(f"flightstack {args.cmd}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
