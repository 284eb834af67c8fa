"""The rig the safety flight tests fly (after tests/flightstack/conftest.py, cut down): the simulated PX4 on free
loopback ports and :class:`flightstack.app.FlightApp` on its own event loop in a background thread, autostarting a
mission 30 m north. The planner is :class:`Stallable`, the straight baseline that can be told to hang.

Every wait is bounded; the fixture stops the application, then the vehicle."""

from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from flightstack.app import AppReport, FlightApp, Mode, Transition
from flightstack.onboard_config import LinkConfig, MissionConfig, OnboardConfig, PlannerStageConfig
from planner.protocol import PlanResult
from planner.straight import StraightPlanner
from sim.presets import load_dynamics_preset
from sim.vehicle import SimPX4

GOAL_NORTH_M = 30.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Stallable(StraightPlanner):
    """The straight baseline; while ``stall`` is set, ``plan`` blocks (a hung planner) until it is cleared or
    5 s have passed."""

    name = "stallable"

    def __init__(self) -> None:
        super().__init__()
        self._go = threading.Event()
        self._go.set()

    @property
    def stall(self) -> bool:
        return not self._go.is_set()

    @stall.setter
    def stall(self, on: bool) -> None:
        (self._go.clear if on else self._go.set)()

    def plan(self, obs: Any) -> PlanResult:
        self._go.wait(5.0)
        return super().plan(obs)


class FlightRig:
    """SimPX4 + FlightApp (see the module docstring). ``start()``, drive, ``close()``."""

    def __init__(self, app_kwargs: dict[str, Any] | None = None, **sections: Any) -> None:
        self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the vehicle's GCS link lands here, unread
        self.gcs.bind(("127.0.0.1", 0))
        api = free_udp_port()
        self.px4 = SimPX4(dyn_cfg=load_dynamics_preset("ideal"), api_port=api,
                          gcs_port=self.gcs.getsockname()[1],
                          params={"MIS_TAKEOFF_ALT": 1.0, "COM_DISARM_LAND": 0.5})
        cfg = OnboardConfig(
            link=LinkConfig(url=f"udpin://127.0.0.1:{api}", connect_timeout_s=5.0, ready_timeout_s=10.0),
            mission=MissionConfig(takeoff_alt_m=1.0, autostart=True, hold_s=0.3, exit_when_done=True),
            planner=PlannerStageConfig(planner="straight", rate_hz=4.0))
        for name, fields in sections.items():
            cfg = dataclasses.replace(cfg, **{name: dataclasses.replace(getattr(cfg, name), **fields)})
        self.cfg = cfg
        self.planner = Stallable()
        self.app = FlightApp(cfg, planner=self.planner, on_transition=self._on_transition, **(app_kwargs or {}))
        self.report: AppReport | None = None
        self.run_error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> FlightRig:
        self.px4.start()
        self._thread = threading.Thread(target=self._run_app, name="test-app", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the application (as SIGTERM would), then the vehicle; idempotent."""
        try:
            if self._thread is not None and self._thread.is_alive():
                if self._loop is not None:
                    self._loop.call_soon_threadsafe(self.app.request_stop, "test over")
                self._thread.join(20.0)
                assert not self._thread.is_alive(), "the application did not stop within 20 s"
        finally:
            self.px4.stop()
            self.gcs.close()

    def _run_app(self) -> None:
        async def main() -> None:
            self._loop = asyncio.get_running_loop()
            self.report = await self.app.run()

        try:
            asyncio.run(main())
        except BaseException as exc:  # surfaced by the waits
            self.run_error = exc

    def _on_transition(self, tr: Transition) -> None:
        if tr.dst == Mode.READY.value and self.app.goal_ned is None:
            s = self.app.link.snapshot()
            home_d = float(np.nan_to_num(s.home_ned_m[2]))
            self.app.goal_ned = np.array([s.pos_ned_m[0] + GOAL_NORTH_M, s.pos_ned_m[1],
                                          home_d - self.cfg.mission.takeoff_alt_m])

    # ---- driving ------------------------------------------------------------------------------------------

    def in_loop(self, fn: Callable[[], Any], timeout_s: float = 5.0) -> Any:
        """Run ``fn`` on the application's event loop; its result."""
        fut: concurrent.futures.Future = concurrent.futures.Future()

        def call() -> None:
            try:
                fut.set_result(fn())
            except BaseException as exc:
                fut.set_exception(exc)

        self._loop.call_soon_threadsafe(call)
        return fut.result(timeout_s)

    def hang_loop(self, seconds: float) -> float:
        """Block the application's event loop for ``seconds`` (a stage that hangs); the time.monotonic() the
        hang began, once it has."""
        began: concurrent.futures.Future = concurrent.futures.Future()

        def hang() -> None:
            began.set_result(time.monotonic())
            time.sleep(seconds)  # on purpose: the event loop stops

        self._loop.call_soon_threadsafe(hang)
        return began.result(5.0)

    # ---- waiting ------------------------------------------------------------------------------------------

    def wait(self, pred: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.01) -> None:
        deadline = time.monotonic() + timeout_s
        while not pred():
            if time.monotonic() > deadline:
                raise AssertionError(f"{what}: not within {timeout_s} s (mode {self.app.mode.value}, PX4 "
                                     f"{self.px4.flight_mode}, transitions "
                                     f"{[(t.dst, t.cause) for t in self.app.report.transitions]})")
            if self.run_error is not None:
                raise AssertionError(f"{what}: the application's run failed: {self.run_error!r}")
            time.sleep(poll_s)

    def wait_mode(self, mode: Mode, timeout_s: float) -> None:
        self.wait(lambda: self.app.mode is mode, timeout_s, f"the application in {mode.value}")

    def join(self, timeout_s: float) -> AppReport:
        """Wait for the run to end by itself; its report."""
        self._thread.join(timeout_s)
        assert not self._thread.is_alive(), f"the application still runs after {timeout_s} s ({self.app.mode})"
        assert self.run_error is None, repr(self.run_error)
        return self.report

    def causes(self, dst: str) -> list[str]:
        return [t.cause for t in self.app.report.transitions if t.dst == dst]


@pytest.fixture
def flight_rig():
    """``make(**sections)`` → a started :class:`FlightRig` (autostart); every rig made is closed afterwards."""
    rigs: list[FlightRig] = []

    def make(app_kwargs: dict[str, Any] | None = None, **sections: Any) -> FlightRig:
        rig = FlightRig(app_kwargs, **sections)
        rigs.append(rig)
        return rig.start()

    try:
        yield make
    finally:
        for rig in reversed(rigs):
            rig.close()
