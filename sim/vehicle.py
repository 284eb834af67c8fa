"""A simulated PX4 that speaks real MAVLink on loopback UDP: the vehicle a MAVSDK client (control/) flies in tests
and in ``flightstack vehicle``, without PX4 SITL.

Why pymavlink and not a native server (PX4 SITL, MAVSDK's server components): the sim has full control of PX4's
documented behaviour that the onboard stack depends on -- custom modes, COMMAND_ACK results with PX4's STATUSTEXT
reasons, the offboard-loss rules, forwarding between ports -- and fault hooks inside it, with no extra native
process to build, start and kill.

Two links, as PX4 SITL has: the offboard/API link sends to ``host:api_port`` (14540; MAVSDK listens with
``udpin://0.0.0.0:14540``) and the ground-station link to ``host:gcs_port`` (14550). The vehicle is system 1,
component 1 (MAV_COMP_ID_AUTOPILOT1). As PX4 with forwarding on, a message from one link goes on to the other unless
it is addressed to the autopilot alone (so the companion's HEARTBEAT/STATUSTEXT/PARAM_VALUE reach the ground station,
and the ground station's PARAM_SET/COMMAND_LONG for component 191 reach the companion). Commands and setpoints for
another system are ignored (and forwarded); commands for another component are forwarded, never answered.

Motion: :class:`sim.dynamics.Multicopter` stepped at its rate_hz against the wall clock on a physics thread (a late
thread catches up at most 10 steps, then drops the lag); telemetry reports its ``estimate()`` where it has one.
Flight logic: :mod:`sim.vehicle_commander`; streams: :mod:`sim.vehicle_telemetry`; PX4 constants and parameters:
:mod:`sim.vehicle_px4`.

RC: RC_CHANNELS_OVERRIDE (from either link) is the vehicle's RC. It streams RC_CHANNELS with those values (0 and
UINT16_MAX read as unused) to both links. When overrides stop for COM_RC_LOSS_T, RC is lost: RC_CHANNELS stop (PX4
sends them only for new RC input) and SYS_STATUS drops its RC_RECEIVER health bit (MAVSDK's rc_status).

Fault hooks (tests and ``flightstack vehicle`` flags): :class:`sim.vehicle_faults.FaultHooks`.
"""

from __future__ import annotations

import dataclasses
import math
import select
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim.dynamics import DynamicsConfig, Multicopter, VehicleState
from sim.vehicle_commander import ACCEPTED, DENIED, UNSUPPORTED, Command, Commander, Transition
from sim.vehicle_faults import API, FaultHooks
from sim.vehicle_link import MavlinkUdpLink
from sim.vehicle_px4 import (
    API_STREAMS_HZ,
    GCS_STREAMS_HZ,
    PARAMS,
    STREAM_IDS,
    VehicleConfig,
    dynamics_params,
    param_from_wire,
    param_to_wire,
    setpoint_from_global_int,
    setpoint_from_local_ned,
    setpoint_is_empty,
)
from sim.vehicle_telemetry import BUILDERS, GpsState, Snapshot, autopilot_version

GCS = "gcs"
STREAM_NAMES = {v: k for k, v in STREAM_IDS.items()}
MAX_CATCH_UP_STEPS = 10
JOIN_TIMEOUT_S = 5.0


class SimPX4(FaultHooks):
    """The simulated PX4. ``with SimPX4(api_port=p, gcs_port=q) as px4: ...`` or start()/stop().

    Keyword overrides replace :class:`VehicleConfig` fields; ``dyn_cfg`` None loads the ``px4_sih`` preset."""

    def __init__(self, cfg: VehicleConfig | None = None, dyn_cfg: DynamicsConfig | None = None, **overrides):
        self.cfg = dataclasses.replace(cfg or VehicleConfig(), **overrides)
        if dyn_cfg is None:
            from sim.presets import load_dynamics_preset

            dyn_cfg = load_dynamics_preset("px4_sih")
        self.dyn_cfg = dyn_cfg
        unknown = sorted(set(self.cfg.params) - set(PARAMS))
        if unknown:
            raise ValueError(f"params: unknown PX4 parameter {unknown[0]!r} (known: {', '.join(sorted(PARAMS))})")
        self._params = {name: p.default for name, p in PARAMS.items()} | dynamics_params(dyn_cfg)
        self._params |= {k: float(v) for k, v in self.cfg.params.items()}
        start = np.array(self.cfg.pos_ned_m, dtype=float)
        self._dyn = Multicopter(dyn_cfg, start, seed=self.cfg.seed, yaw_rad=self.cfg.yaw_rad)
        self._t0 = time.monotonic()
        self._lock = threading.RLock()
        self._cmdr = Commander(self._dyn, self._params, self.cfg.home, start, self._statustext, self._t0)
        self._cmdr.gps = GpsState(fix_type=self.cfg.gps_fix_type, satellites=self.cfg.satellites)
        self._links: dict[str, MavlinkUdpLink] = {}
        self._rates = {API: dict(API_STREAMS_HZ), GCS: dict(GCS_STREAMS_HZ)}
        self._due = {API: {}, GCS: {}}
        self._stall_until = 0.0
        self._stall_keeps_heartbeat = True
        self._texts: list[tuple[float, int, str]] = []
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._state = "new"
        self._uid = 0x5349_4D50_5834_0000 + self.cfg.seed  # "SIMPX4"

    # --- lifecycle -----------------------------------------------------------------------------------------

    def start(self) -> SimPX4:
        """Open both links and start the physics and receive threads (a second call does nothing)."""
        if self._state == "running":
            return self
        if self._state == "stopped":
            raise RuntimeError("SimPX4: a stopped vehicle cannot restart; create a new one")
        c = self.cfg
        self._links = {API: MavlinkUdpLink(API, c.host, c.api_port, c.api_local_port),
                       GCS: MavlinkUdpLink(GCS, c.host, c.gcs_port, c.gcs_local_port)}
        self._threads = [threading.Thread(target=self._physics_loop, name="simpx4-physics", daemon=True),
                         threading.Thread(target=self._receive_loop, name="simpx4-receive", daemon=True)]
        self._state = "running"
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        """Stop and join both threads and close the sockets; idempotent. Raises if a thread will not end."""
        if self._state != "running":
            self._state = "stopped"
            return
        self._stop.set()
        for t in self._threads:
            t.join(JOIN_TIMEOUT_S)
        alive = [t.name for t in self._threads if t.is_alive()]
        for link in self._links.values():
            link.close()
        self._state = "stopped"
        if alive:
            raise RuntimeError(f"SimPX4.stop: threads still running after {JOIN_TIMEOUT_S} s: {alive}")

    def __enter__(self) -> SimPX4:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def local_ports(self) -> dict[str, int]:
        """The UDP ports the links bound ({'api': ..., 'gcs': ...}), once started."""
        return {name: link.local_port for name, link in self._links.items()}

    # --- what tests ask ------------------------------------------------------------------------------------

    def truth(self) -> VehicleState:
        with self._lock:
            return self._cmdr.truth()

    def estimate(self) -> VehicleState:
        with self._lock:
            return self._cmdr.estimate()

    @property
    def flight_mode(self) -> str:
        """The mode's name: HOLD, TAKEOFF, LAND, RETURN_TO_LAUNCH, OFFBOARD, POSCTL, ... (vehicle_px4.MODES)."""
        return self._cmdr.mode.name

    @property
    def armed(self) -> bool:
        return self._cmdr.armed

    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE_*."""
        with self._lock:
            return self._cmdr.landed_state()

    def transitions(self) -> list[Transition]:
        """Every mode change with its cause (and refused requests, old == new), oldest first."""
        with self._lock:
            return list(self._cmdr.transitions)

    def statustexts(self) -> list[tuple[float, int, str]]:
        """(time.monotonic(), MAV_SEVERITY, text) of every STATUSTEXT the vehicle sent."""
        with self._lock:
            return list(self._texts)

    def param(self, name: str) -> float:
        with self._lock:
            return self._params[name]

    def set_param(self, name: str, value: float) -> None:
        """Set a parameter as PARAM_SET would (and tell both links), for tests and the CLI."""
        if name not in PARAMS:
            raise KeyError(f"unknown PX4 parameter {name!r}")
        with self._lock:
            self._params[name] = float(value)
        for link in self._links.values():
            self._send_param(link, name)

    def setpoint_stats(self, window_s: float | None = None, between: tuple[float, float] | None = None) -> dict:
        """How the offboard setpoints arrived (all of them, the last ``window_s`` s, or ``between`` two
        time.monotonic() stamps): count, rate_hz, interval_p50_s, interval_p99_s, interval_max_s, last_age_s.
        Stamped on arrival at the vehicle."""
        return self._cmdr.setpoints.stats(window_s, between=between)

    # --- physics thread ------------------------------------------------------------------------------------

    def _physics_loop(self) -> None:
        dt = 1.0 / self.dyn_cfg.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_t:
                self._stop.wait(next_t - now)
                continue
            for _ in range(MAX_CATCH_UP_STEPS):
                self._tick(next_t)
                next_t += dt
                if next_t > now:
                    break
            if next_t <= now:  # still behind: the wall clock wins, the lag is dropped
                next_t = now + dt

    def _tick(self, now: float) -> None:
        with self._lock:
            self._cmdr.tick(now)
            snap = self._snapshot(now)
            stalled = now < self._stall_until
            keep_hb = self._stall_keeps_heartbeat
        for name, link in self._links.items():
            for stream, hz in self._rates[name].items():
                if hz <= 0.0 or now < self._due[name].get(stream, 0.0):
                    continue
                self._due[name][stream] = max(self._due[name].get(stream, now) + 1.0 / hz, now)
                if stalled and (stream != "HEARTBEAT") == keep_hb:  # keep_hb: only HEARTBEAT goes on
                    continue
                msg = BUILDERS[stream](snap)
                if msg is not None:
                    link.send(msg)

    def _snapshot(self, now: float) -> Snapshot:
        c = self._cmdr
        remaining = max(0.0, 1.0 - (now - c.armed_at_s) / 1200.0) if c.armed else 1.0  # 20 min pack
        return Snapshot(int((now - self._t0) * 1000), c.estimate(), c.armed, c.mode, c.landed_state(), c.gps,
                        remaining, c.rc_channels if c.rc_present(now) else None, c.prearm_failure() is None,
                        self.cfg.home, c.home_ned_m, int(time.time() * 1e6))

    # --- receive thread ------------------------------------------------------------------------------------

    def _receive_loop(self) -> None:
        links = list(self._links.values())
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([lk.sock for lk in links], [], [], 0.05)
            except (OSError, ValueError):  # a socket closed under us: stopping
                return
            for link in links:
                if link.sock in ready:
                    for msg in link.receive():
                        self._on_message(link, msg)

    def _on_message(self, link: MavlinkUdpLink, msg) -> None:
        other = self._links[GCS if link.name == API else API]
        tsys = getattr(msg, "target_system", None)
        tcomp = getattr(msg, "target_component", None)
        for_us = tsys in (None, 0, 1) and tcomp in (None, 0, mavlink.MAV_COMP_ID_AUTOPILOT1)
        if not (tsys == 1 and tcomp in (None, mavlink.MAV_COMP_ID_AUTOPILOT1)):
            other.send_raw(msg.get_msgbuf())  # PX4's forwarding: all but what is addressed to the autopilot alone
        if for_us:
            self._handle(link, msg)

    def _handle(self, link: MavlinkUdpLink, msg) -> None:
        kind = msg.get_type()
        now = time.monotonic()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if msg.target_system == 1:  # a broadcast command (system 0) is not answered
                self._on_command(link, msg, now)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and msg.target_system == 1:
            sp = setpoint_from_local_ned(msg, now)
            if sp is not None and not setpoint_is_empty(sp):
                with self._lock:
                    self._cmdr.on_setpoint(sp)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT" and msg.target_system == 1:
            sp = setpoint_from_global_int(msg, self.cfg.home, now)
            if sp is not None and not setpoint_is_empty(sp):
                with self._lock:
                    self._cmdr.on_setpoint(sp)
        elif kind == "RC_CHANNELS_OVERRIDE" and msg.target_system == 1:
            chans = [getattr(msg, f"chan{i}_raw", 0) for i in range(1, 19)]
            with self._lock:
                self._cmdr.on_rc_override(chans, now)
        elif kind == "PARAM_REQUEST_LIST" and msg.target_system == 1:
            for name in PARAMS:
                self._send_param(link, name)
        elif kind == "PARAM_REQUEST_READ" and msg.target_system == 1:
            names = list(PARAMS)
            name = msg.param_id if msg.param_index < 0 else (names[msg.param_index]
                                                             if msg.param_index < len(names) else None)
            if name in PARAMS:  # PX4 does not answer for a name it does not have
                self._send_param(link, name)
        elif kind == "PARAM_SET" and msg.target_system == 1:
            self._on_param_set(msg)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            link.send(mavlink.MAVLink_timesync_message(time.monotonic_ns(), msg.ts1, msg.get_srcSystem(),
                                                       msg.get_srcComponent()))
        # SET_ATTITUDE_TARGET and everything else: not simulated, ignored (but forwarded, see _on_message)

    def _on_command(self, link: MavlinkUdpLink, msg, now: float) -> None:
        if msg.get_type() == "COMMAND_INT":
            cmd = Command(msg.command, msg.param1, msg.param2, msg.param3, msg.param4,
                          msg.x * 1e-7 if msg.x else math.nan, msg.y * 1e-7 if msg.y else math.nan, msg.z)
        else:
            cmd = Command(msg.command, msg.param1, msg.param2, msg.param3, msg.param4,
                          msg.param5 if msg.param5 else math.nan, msg.param6 if msg.param6 else math.nan,
                          msg.param7)
        result, reply = self._link_command(link, cmd, now)
        if result is None:
            with self._lock:
                result = self._cmdr.command(cmd, now)
        link.send(mavlink.MAVLink_command_ack_message(cmd.command, result, 0, 0, msg.get_srcSystem(),
                                                      msg.get_srcComponent()))
        if reply is not None:
            link.send(reply)

    def _link_command(self, link: MavlinkUdpLink, cmd: Command, now: float):
        """The commands about the link rather than the flight: (MAV_RESULT, message to send after the ACK);
        (None, None) for the commander's commands."""
        c = cmd.command
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = STREAM_NAMES.get(int(cmd.p1))
            if name is None:
                return DENIED, None
            interval_us = cmd.p2
            default = (API_STREAMS_HZ if link.name == API else GCS_STREAMS_HZ)[name]
            hz = default if interval_us == 0 else (0.0 if interval_us < 0 else 1e6 / interval_us)
            with self._lock:
                self._rates[link.name][name] = hz
                self._due[link.name][name] = now
            return ACCEPTED, None
        if c == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = STREAM_NAMES.get(int(cmd.p1))
            if name is None:
                return DENIED, None
            hz = self._rates[link.name][name]
            return ACCEPTED, mavlink.MAVLink_message_interval_message(int(cmd.p1), int(1e6 / hz) if hz > 0 else -1)
        if c in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                 mavlink.MAV_CMD_GET_HOME_POSITION):
            msg_id = {mavlink.MAV_CMD_REQUEST_MESSAGE: cmd.p1,
                      mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                      mavlink.MAV_CMD_GET_HOME_POSITION: mavlink.MAVLINK_MSG_ID_HOME_POSITION}[c]
            msg = self._requested(int(msg_id), now)
            return (ACCEPTED, msg) if msg is not None else (UNSUPPORTED, None)
        return None, None

    def _requested(self, msg_id: int, now: float):
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return autopilot_version(self._uid)
        name = STREAM_NAMES.get(msg_id)
        if name is None:
            return None
        with self._lock:
            snap = self._snapshot(now)
        return BUILDERS[name](snap)

    # --- parameters and messages ---------------------------------------------------------------------------

    def _on_param_set(self, msg) -> None:
        name = msg.param_id
        if name not in PARAMS:
            return
        p = PARAMS[name]
        if p.writable:
            with self._lock:
                self._params[name] = float(param_from_wire(msg.param_value, p.int32))
        else:
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"{name} is fixed in the simulator")
        for link in self._links.values():  # PX4 tells every link of a parameter change
            self._send_param(link, name)

    def _send_param(self, link: MavlinkUdpLink, name: str) -> None:
        names = list(PARAMS)
        p = PARAMS[name]
        kind = mavlink.MAV_PARAM_TYPE_INT32 if p.int32 else mavlink.MAV_PARAM_TYPE_REAL32
        with self._lock:
            value = self._params[name]
        link.send(mavlink.MAVLink_param_value_message(name.encode(), param_to_wire(value, p.int32), kind,
                                                      len(names), names.index(name)))

    def _statustext(self, severity: int, text: str) -> None:
        """A STATUSTEXT to both links (PX4's mavlink_log goes to every link), kept for :meth:`statustexts`."""
        self._texts.append((time.monotonic(), severity, text))
        msg = mavlink.MAVLink_statustext_message(severity, text[:50].encode())
        for link in self._links.values():
            link.send(msg)
