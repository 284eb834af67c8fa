"""The fault injector of ``flightstack sim --fault`` (offline): a thread of its own, so that it goes on injecting
and timing while the application's event loop hangs (``loop-hang``). It injects each fault at its time, then
polls at 100 Hz for the fault's safe state and records when it first held."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from flightstack.app import Mode
from flightstack.sim_faults import Fault, FaultOutcome, hang_loop, send_sigterm

POLL_S = 0.01
WAIT_SAFE_S = 20.0
"""How long after a fault the injector looks for its safe state before calling it missed."""
RC_CHANNEL_US = 1600
"""The RC knob's pulse before an rc-loss (off the safe end, so that losing it shows)."""


class Injector:
    def __init__(self, app: Any, px4: Any, frames: Any, faults: tuple[Fault, ...], loop: Any) -> None:
        self.app, self.px4, self.frames, self.loop = app, px4, frames, loop
        self.outcomes = [FaultOutcome(f) for f in sorted(faults, key=lambda f: f.at_s)]
        self.faulty: Any = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fault-injector", daemon=True)
        self._rc: Any = None
        self._rc_on = threading.Event()

    def start(self) -> None:
        if any(o.fault.name == "rc-loss" for o in self.outcomes):
            self._start_rc()
        if any(o.fault.name == "offboard-reject" for o in self.outcomes) and self.px4 is not None:
            pass  # injected at its time like the rest (T = 0: before the application asks for offboard)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._rc_on.clear()
        self._thread.join(5.0)
        if self._rc is not None:
            self._rc[1].join(5.0)
            self._rc[0].close()

    # ---- the thread ---------------------------------------------------------------------------------------

    def _run(self) -> None:
        for o in self.outcomes:
            while not self._stop.is_set() and self.app.now_s() < o.fault.at_s:
                time.sleep(POLL_S)
            if self._stop.is_set():
                return
            o.injected_s = self.app.now_s()
            self._inject(o)
            if o.fault.name == "offboard-reject":  # timed from the application's request for offboard
                while not self._stop.is_set() and self.app.streamer is None:
                    time.sleep(POLL_S)
                o.injected_s = self.app.now_s()
            deadline = time.monotonic() + WAIT_SAFE_S
            while time.monotonic() < deadline:
                if self._stop.is_set():  # the run has ended: how it left the vehicle is the last word
                    if o.safe_s is None:
                        o.safe_s = self._safe_since(o)
                    break
                self._count_bad_flown(o)
                t = self._safe_since(o)
                if t is not None and o.safe_s is None:
                    o.safe_s = t
                if o.safe_s is not None and not o.fault.name.startswith("planner-"):
                    break
                time.sleep(POLL_S)  # planner faults: watched to the end for a bad plan reaching the stream
            self._details(o)

    def _count_bad_flown(self, o: FaultOutcome) -> None:
        """Planner faults: any setpoint sent from a corrupted plan (there must be none)."""
        if not o.fault.name.startswith("planner-"):
            return
        stream = self.app.streamer
        last = stream.last if stream is not None else None
        if last is not None and last.planner in ("nan", "into-obstacle"):
            o.detail["bad_flown"] = o.detail.get("bad_flown", 0) + 1

    def _inject(self, o: FaultOutcome) -> None:
        name, px4 = o.fault.name, self.px4
        if name == "camera-stall":
            self.frames.stalled = True
        elif name == "camera-drop":
            self.frames.dropped = True
        elif name == "telemetry-stall":
            began = px4.hook("stall_telemetry", 5.0, True)  # in the vehicle's process: timed from when it began
            o.injected_s = self.app.now_s() - (time.monotonic() - began)
        elif name.startswith("planner-"):
            if self.faulty is not None:
                self.faulty.active = True
        elif name == "loop-hang":
            self.loop.call_soon_threadsafe(hang_loop, 3.0)
        elif name == "offboard-reject":
            px4.hook("refuse_offboard", "injected: offboard rejected")
        elif name == "geofence-breach":
            self.loop.call_soon_threadsafe(self._shrink_fence)
        elif name == "rc-loss":
            self._rc_on.clear()
        elif name == "gps-degrade":
            px4.hook("degrade_gps", 3, 2.0, 10)  # RTK fixed -> 3D
            o.detail["rtk_to_3d_s"] = round(self.app.now_s(), 3)
            time.sleep(2.0)
            px4.hook("degrade_gps", 1, 50.0, 3)  # -> no fix
            o.injected_s = self.app.now_s()  # the safe state answers the loss of the fix
        elif name == "sigterm":
            self.loop.call_soon_threadsafe(send_sigterm)

    def _shrink_fence(self) -> None:
        """A fence (about home, as the configured one) the vehicle is already outside of: 1 m inside its distance
        from home, or where it is still within 1.5 m of home, a ceiling 0.5 m under it."""
        import dataclasses

        import numpy as np

        app = self.app
        s = app.link.snapshot()
        home = app.fence.home_ned_m
        d = float(np.hypot(*(s.pos_ned_m - home)[:2]))
        if d >= 1.5:
            cfg = dataclasses.replace(app.fence.cfg, shape="cylinder", radius_m=d - 1.0)
        else:
            ceiling = max(float(home[2] - s.pos_ned_m[2]) - 0.5, 0.5)
            cfg = dataclasses.replace(app.fence.cfg, ceiling_m=ceiling, floor_m=ceiling - 1.0)
        app.set_geofence(cfg)

    def _safe_since(self, o: FaultOutcome) -> float | None:
        """When the fault's safe state first held (the application's clock), or None yet."""
        app, name, now = self.app, o.fault.name, self.app.now_s()
        mode = app.mode
        if name in ("camera-stall", "camera-drop", "telemetry-stall"):  # the mode's own stamp, not the poll's
            stale = "telemetry" if name == "telemetry-stall" else "depth"  # held for this input, not another
            return next((t.t_s for t in list(app.report.transitions) if t.t_s >= (o.injected_s or 0.0)
                         and t.dst in (Mode.HOLD.value, Mode.FAILSAFE.value) and stale in t.cause), None)
        if name.startswith("planner-"):
            first = self.faulty.first_bad_s if self.faulty is not None else None
            if first is None:
                return None
            after = [t for t in app.report.fallback_at_s if t >= first - 1e-6]
            return after[0] if after else None
        if name == "loop-hang":
            return now if self._px4_mode() not in ("OFFBOARD", None) else None
        if name == "offboard-reject":
            return now if mode is Mode.FAILSAFE and self._px4_mode() != "OFFBOARD" else None
        if name == "geofence-breach":
            return now if mode is Mode.FAILSAFE and self._px4_mode() != "OFFBOARD" else None
        if name == "rc-loss":
            knob = getattr(app._planner, "knob", None)
            if knob is None or not app.report.rtg:
                return None
            return now if abs(app.report.rtg[-1][1] - knob.safe) < 1e-6 else None
        if name == "gps-degrade":  # the application's own answer to the lost fix: PX4 lands
            return now if app.report.gps_losses > 0 and self._px4_mode() == "LAND" else None
        if name == "sigterm":
            stream = app.streamer
            return now if self._px4_mode() not in ("OFFBOARD", None) and (stream is None or not stream.running) \
                else None
        return None

    def _px4_mode(self) -> str | None:
        if self.px4 is not None:
            try:
                return self.px4.flight_mode
            except RuntimeError:
                return None
        return self.app.link.snapshot().flight_mode

    def _details(self, o: FaultOutcome) -> None:
        app = self.app
        if o.fault.name.startswith("planner-") and self.faulty is not None:
            o.detail.setdefault("bad_flown", 0)
            o.detail.update(bad_outputs=self.faulty.bad_outputs, gate_refusals=app.report.gated_steps,
                            planner_errors=app.report.planner_errors)
        if o.fault.name == "loop-hang":
            o.detail["loop_guard_trips"] = app.report.loop_guard_trips
        o.detail["mode_after"] = app.mode.value
        o.detail["vehicle_mode_after"] = self._px4_mode()

    # ---- the RC transmitter (rc-loss) ---------------------------------------------------------------------

    def _start_rc(self) -> None:
        """A ground station sending RC_CHANNELS_OVERRIDE on the vehicle's GCS link, as a transmitter would."""
        import os

        os.environ["MAVLINK20"] = "1"  # 18 channels: RC_CHANNELS_OVERRIDE's extension fields are MAVLink 2's
        from pymavlink import mavutil

        mavutil.set_dialect("common")
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.px4.gcs_port}", source_system=255,
                                         source_component=190)
        self._rc_on.set()
        channel = self.app.cfg.rc.channel

        def send() -> None:
            while not self._stop.is_set() and self._rc_on.is_set():
                gcs.recv_match(blocking=False)  # learn the vehicle's address from what it sends
                chans = [65535] * 18
                chans[channel - 1] = RC_CHANNEL_US
                try:  # goes to the vehicle once it has been heard (pymavlink's udpin answers its clients)
                    gcs.mav.rc_channels_override_send(1, 1, *chans)
                except OSError:
                    pass
                time.sleep(0.05)

        thread = threading.Thread(target=send, name="rc-transmitter", daemon=True)
        thread.start()
        self._rc = (gcs, thread)


def safe_state_missing(o: FaultOutcome) -> bool:
    return o.safe_s is None or not math.isfinite(o.safe_s)
