"""`flightstack vehicle`: run the simulated PX4 (sim/vehicle.py) in the foreground until SIGINT/SIGTERM, for a MAVSDK
client (the onboard stack, a MAVSDK script) and a ground station to connect to, as they would to PX4 SITL."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from flightstack.usage import UsageError

GPS_FIXES = {"none": 1, "3d": 3, "rtk-float": 5, "rtk-fixed": 6}
"""--gps-fix names to GPS_FIX_TYPE_* values."""


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    vp = sub.add_parser("vehicle", help="a simulated PX4 on loopback MAVLink (API link 14540, ground station "
                                        "14550) until Ctrl-C")
    add_arguments(vp)
    return vp


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--api-port", type=int, default=14540, metavar="PORT",
                   help="UDP port the API link sends to (MAVSDK: udpin://0.0.0.0:PORT)")
    p.add_argument("--gcs-port", type=int, default=14550, metavar="PORT", help="UDP port the ground-station link "
                                                                                 "sends to (QGroundControl)")
    p.add_argument("--host", default="127.0.0.1", help="address both links bind and send to")
    p.add_argument("--dynamics", default="px4_sih", metavar="NAME|YAML",
                   help="the vehicle: a preset in config/dynamics (ideal, px4_sih) or a YAML with a dynamics: section")
    p.add_argument("--home", default=None, metavar="LAT,LON,ALT",
                   help="where the local origin is: degrees, degrees, m AMSL (default: PX4 SITL's, Zurich)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a PX4 parameter at boot, e.g. MIS_TAKEOFF_ALT=1.5 (repeatable)")
    p.add_argument("--gps-fix", default="3d", choices=sorted(GPS_FIXES), help="the GPS fix (none: arming refused)")
    p.add_argument("--refuse-arming", default=None, metavar="REASON",
                   help='refuse arming with "Arming denied: REASON"')
    p.add_argument("--refuse-offboard", action="store_true", help="refuse every switch to offboard")
    p.add_argument("--drop-api-link", default=None, metavar="AT:FOR",
                   help="AT s after start, the API link goes silent both ways for FOR s")
    p.add_argument("--stall-telemetry", default=None, metavar="AT:FOR",
                   help="AT s after start, every stream but HEARTBEAT stops for FOR s")


def _at_for(flag: str, text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        at, dur = (float(x) for x in text.split(":"))
    except ValueError:
        raise UsageError(f"{flag}: expected AT:FOR in seconds, e.g. 10:3, got {text!r}") from None
    if at < 0 or dur <= 0:
        raise UsageError(f"{flag}: AT must be >= 0 and FOR > 0, got {text!r}")
    return at, dur


def _vehicle(args: argparse.Namespace):
    """The SimPX4 the flags describe (not started)."""
    from core.config import ConfigError
    from sim.presets import load_dynamics_preset
    from sim.vehicle import SimPX4
    from sim.vehicle_px4 import PARAMS, Home

    try:
        dyn = load_dynamics_preset(args.dynamics)
    except (ConfigError, FileNotFoundError) as exc:
        raise UsageError(f"--dynamics: {exc}") from None
    home = Home()
    if args.home is not None:
        try:
            lat, lon, alt = (float(x) for x in args.home.split(","))
        except ValueError:
            raise UsageError(f"--home: expected LAT,LON,ALT, e.g. 47.3977,8.5456,488, got {args.home!r}") from None
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise UsageError(f"--home: latitude/longitude out of range: {args.home!r}")
        home = Home(lat, lon, alt)
    params = {}
    for item in args.param:
        name, _, value = item.partition("=")
        if name not in PARAMS:
            raise UsageError(f"--param {item}: unknown parameter {name!r} (known: {', '.join(sorted(PARAMS))})")
        if not PARAMS[name].writable:
            raise UsageError(f"--param {item}: {name} is fixed (it mirrors the dynamics preset)")
        try:
            params[name] = float(value)
        except ValueError:
            raise UsageError(f"--param {item}: expected NAME=NUMBER") from None
    for flag, port in (("--api-port", args.api_port), ("--gcs-port", args.gcs_port)):
        if not 1 <= port <= 65535:
            raise UsageError(f"{flag}: not a UDP port: {port}")
    px4 = SimPX4(dyn_cfg=dyn, api_port=args.api_port, gcs_port=args.gcs_port, host=args.host, home=home,
                 gps_fix_type=GPS_FIXES[args.gps_fix], params=params)
    if args.refuse_arming:
        px4.refuse_arming(args.refuse_arming)
    if args.refuse_offboard:
        px4.refuse_offboard("refused by --refuse-offboard")
    return px4


def cmd_vehicle(args: argparse.Namespace) -> int:
    drop = _at_for("--drop-api-link", args.drop_api_link)
    stall = _at_for("--stall-telemetry", args.stall_telemetry)
    px4 = _vehicle(args)
    done = threading.Event()
    previous = {s: signal.signal(s, lambda *_: done.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            px4.start()
        except OSError as exc:
            raise UsageError(f"cannot open the links ({exc}); is another vehicle or PX4 SITL running?") from None
        print(f"simulated PX4 ready: API link udp {args.host}:{args.api_port}, ground station udp "
              f"{args.host}:{args.gcs_port} (dynamics {args.dynamics}; Ctrl-C to stop)", flush=True)
        t0 = time.monotonic()
        pending = [(at, fire) for at, fire in (
            (drop[0], lambda: px4.drop_api_link(drop[1])) if drop else (None, None),
            (stall[0], lambda: px4.stall_telemetry(stall[1])) if stall else (None, None)) if at is not None]
        while not done.wait(0.1):
            for item in [p for p in pending if time.monotonic() - t0 >= p[0]]:
                item[1]()
                pending.remove(item)
    finally:
        px4.stop()
        for s, handler in previous.items():
            signal.signal(s, handler)
    print("simulated PX4 stopped", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    """`flightstack vehicle` on its own: parse ``argv`` (default sys.argv[1:]) and run."""
    p = argparse.ArgumentParser(prog="flightstack vehicle", description=__doc__)
    add_arguments(p)
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return cmd_vehicle(args)
    except UsageError as exc:
        print(f"flightstack vehicle: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
