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
