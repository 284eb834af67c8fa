"""The rig the application tests fly: the simulated PX4 (sim.vehicle.SimPX4) on free loopback ports, a pymavlink
ground station on its GCS link (system 255, as QGC) and :class:`flightstack.app.FlightApp` on its own event loop in
a background thread, so that a test drives the ground station synchronously, as an operator would.

The planner is :class:`FakeDT`: the straight baseline with a DT's RTG knob and ``set_rtg``, which records every
RTG the application gives it. Every wait is bounded; the fixture stops the application, then the vehicle."""

from __future__ import annotations

import asyncio
import dataclasses
import socket
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from control.params import COMPANION_COMPONENT_ID
from flightstack.app import AppReport, FlightApp, Mode, Transition
from flightstack.onboard_config import LinkConfig, MissionConfig, OnboardConfig, PlannerStageConfig
from planner.dt.card import RTGKnob
from planner.straight import StraightPlanner
from sim.presets import load_dynamics_preset
from sim.vehicle import SimPX4

M = mavutil.mavlink
GCS_SYSID = 255
KNOB = RTGKnob(safe=2.0, efficient=8.0, default=5.0)
"""The fake DT's card knob: FS_RTG is bounded to [2, 8]."""
GOAL_NORTH_M = 30.0
"""Far enough that the planning phase lasts (0.8 m/s) as long as a test needs it."""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakeDT(StraightPlanner):
    """The straight baseline wearing a DT's RTG interface: ``knob`` and ``set_rtg`` (recorded)."""

    name = "fake-dt"

    def __init__(self) -> None:
        super().__init__()
        self.knob = KNOB
        self.rtg_calls: list[tuple[float, float]] = []
        """(time.monotonic(), rtg) of every set_rtg."""

    def set_rtg(self, rtg: float) -> float:
        self.rtg_calls.append((time.monotonic(), float(rtg)))
        return float(rtg)


def onboard_config(api_port: int, **sections: Any) -> OnboardConfig:
    """A short mission (1 m take-off, short hold, the operator's START) on ``api_port``; ``sections`` replace
    fields per section, e.g. ``mission={"autostart": True}``."""
    cfg = OnboardConfig(
        link=LinkConfig(url=f"udpin://127.0.0.1:{api_port}", connect_timeout_s=5.0, ready_timeout_s=10.0),
        mission=MissionConfig(takeoff_alt_m=1.0, autostart=False, hold_s=0.3, exit_when_done=False),
        planner=PlannerStageConfig(planner="straight", rate_hz=4.0))
    for name, fields in sections.items():
        cfg = dataclasses.replace(cfg, **{name: dataclasses.replace(getattr(cfg, name), **fields)})
    return cfg


class AppRig:
    """SimPX4 + ground station + FlightApp (see the module docstring). ``start()``, drive, ``close()``."""

    def __init__(self, vehicle_params: dict[str, float] | None = None, recorders: tuple[Any, ...] = (),
                 **sections: Any) -> None:
        self.gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=GCS_SYSID,
                                              source_component=M.MAV_COMP_ID_MISSIONPLANNER)
        api = free_udp_port()
        self.px4 = SimPX4(dyn_cfg=load_dynamics_preset("ideal"), api_port=api,
                          gcs_port=self.gcs.port.getsockname()[1],
                          params={"MIS_TAKEOFF_ALT": 1.0, "COM_DISARM_LAND": 0.5, **(vehicle_params or {})})
        self.cfg = onboard_config(api, **sections)
        self.planner = FakeDT()
        self.app = FlightApp(self.cfg, planner=self.planner, on_transition=self._on_transition, recorders=recorders)
        self.report: AppReport | None = None
        self.run_error: BaseException | None = None
        self._msgs: list[Any] = []
        self._cv = threading.Condition()
        self._quit = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._threads: list[threading.Thread] = []

    # ---- lifecycle ----------------------------------------------------------------------------------------

    def start(self, wait_ready_s: float | None = 15.0) -> AppRig:
        self.px4.start()
        self._threads = [threading.Thread(target=self._read_gcs, name="test-gcs", daemon=True),
                         threading.Thread(target=self._run_app, name="test-app", daemon=True)]
        for t in self._threads:
            t.start()
        if wait_ready_s is not None:  # READY reached (an autostart goes on from there at once)
            self.wait(lambda: any(t.dst == Mode.READY.value for t in self.app.report.transitions), wait_ready_s,
                      "the application READY")
        return self

    def close(self) -> None:
        """Stop the application (as SIGTERM would), then the ground station and the vehicle; idempotent."""
        app_thread = self._threads[1] if len(self._threads) > 1 else None
        try:
            if app_thread is not None and app_thread.is_alive():
                if self._loop is not None:
                    self._loop.call_soon_threadsafe(self.app.request_stop, "test over")
                app_thread.join(20.0)
                assert not app_thread.is_alive(), "the application did not stop within 20 s"
        finally:
            self._quit.set()
            for t in self._threads[:1]:
                t.join(2.0)
            self.px4.stop()
            self.gcs.close()

    def _run_app(self) -> None:
        async def main() -> None:
            self._loop = asyncio.get_running_loop()
            self.report = await self.app.run()

        try:
            asyncio.run(main())
        except BaseException as exc:  # surfaced by the tests that wait on the run
            self.run_error = exc

    def join(self, timeout_s: float) -> AppReport:
        """Wait for the application's run to end by itself; its report."""
        self._threads[1].join(timeout_s)
        assert not self._threads[1].is_alive(), f"the application still runs after {timeout_s} s ({self.app.mode})"
        assert self.run_error is None, repr(self.run_error)
        return self.report

    def _on_transition(self, tr: Transition) -> None:
        if tr.dst == Mode.READY.value and self.app.goal_ned is None:
            s = self.app.link.snapshot()
            home_d = float(np.nan_to_num(s.home_ned_m[2]))
            self.app.goal_ned = np.array([s.pos_ned_m[0] + GOAL_NORTH_M, s.pos_ned_m[1],
                                          home_d - self.cfg.mission.takeoff_alt_m])

    # ---- waiting ------------------------------------------------------------------------------------------

    def wait_mode(self, mode: Mode, timeout_s: float) -> None:
        self.wait(lambda: self.app.mode is mode, timeout_s, f"the application in {mode.value}")

    def wait(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not pred():
            if time.monotonic() > deadline:
                raise AssertionError(f"{what}: not within {timeout_s} s (mode {self.app.mode.value}, "
                                     f"transitions {[(t.dst, t.cause) for t in self.app.report.transitions]})")
            if self.run_error is not None:
                raise AssertionError(f"{what}: the application's run failed: {self.run_error!r}")
            time.sleep(0.02)

    # ---- the ground station -------------------------------------------------------------------------------

    def _read_gcs(self) -> None:
        while not self._quit.is_set():
            m = self.gcs.recv_match(blocking=True, timeout=0.05)
            if m is None or m.get_type() == "BAD_DATA":
                continue
            with self._cv:
                self._msgs.append(m)
                self._cv.notify_all()

    def mark(self) -> int:
        """Where the ground station's inbox is now: ``wait_msg(..., since=mark)`` sees only what came after."""
        with self._cv:
            return len(self._msgs)

    def wait_msg(self, kind: str, pred: Callable[[Any], bool] = lambda m: True, timeout_s: float = 3.0,
                 since: int = 0) -> Any:
        """The first ``kind`` message (since ``since``) for which ``pred`` holds, or None after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                for m in self._msgs[since:]:
                    if m.get_type() == kind and pred(m):
                        return m
                since = len(self._msgs)
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(left)

    def messages(self, kind: str, since: int = 0) -> list[Any]:
        with self._cv:
            return [m for m in self._msgs[since:] if m.get_type() == kind]

    def text(self, fragment: str, since: int, timeout_s: float = 3.0) -> Any:
        """A STATUSTEXT from the companion containing ``fragment``."""
        return self.wait_msg("STATUSTEXT", lambda m: fragment in m.text and m.get_srcComponent() != 1,
                             timeout_s, since)

    def param_set(self, name: str, value: float, param_type: int = M.MAV_PARAM_TYPE_REAL32) -> int:
        """PARAM_SET to the companion's component, an INT32 value bytewise (as PX4 and MAVSDK encode it);
        returns the inbox mark from before it was sent."""
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if param_type == M.MAV_PARAM_TYPE_INT32 \
            else value
        n = self.mark()
        self.gcs.mav.param_set_send(1, COMPANION_COMPONENT_ID, name.encode(), wire, param_type)
        return n

    @staticmethod
    def param_value(msg: Any) -> float:
        """A PARAM_VALUE's value, an INT32 one decoded from its bytewise encoding."""
        if msg.param_type == M.MAV_PARAM_TYPE_INT32:
            return float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
        return float(msg.param_value)

    def command(self, command: int, *params: float, sysid: int = GCS_SYSID) -> int:
        """COMMAND_LONG to the companion's component from system ``sysid``; returns the inbox mark."""
        p = [*params, *([0.0] * (7 - len(params)))]
        n = self.mark()
        mav = self.gcs.mav
        own, mav.srcSystem = mav.srcSystem, sysid
        try:
            mav.command_long_send(1, COMPANION_COMPONENT_ID, command, 0, *p)
        finally:
            mav.srcSystem = own
        return n

    def ack(self, command: int, since: int, sysid: int = GCS_SYSID, timeout_s: float = 3.0) -> Any:
        """The companion's COMMAND_ACK of ``command`` to system ``sysid``."""
        return self.wait_msg("COMMAND_ACK", lambda m: m.command == command and m.target_system == sysid
                             and m.get_srcComponent() == COMPANION_COMPONENT_ID, timeout_s, since)


@pytest.fixture
def app_rig():
    """``make(**sections)`` → a started :class:`AppRig` in READY; every rig made is closed afterwards."""
    rigs: list[AppRig] = []

    def make(vehicle_params: dict[str, float] | None = None, wait_ready_s: float | None = 15.0,
             recorders: tuple[Any, ...] = (), **sections: Any) -> AppRig:
        rig = AppRig(vehicle_params, recorders, **sections)
        rigs.append(rig)
        return rig.start(wait_ready_s)

    try:
        yield make
    finally:
        for rig in reversed(rigs):
            rig.close()
