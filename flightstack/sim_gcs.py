"""A ground station for simulated flights (offline): it sets a companion parameter at a time, as an operator in
QGroundControl would — ``flightstack sim --rtg-switch T:R0:R1`` sends ``PARAM_SET FS_RTG R1`` T s after the start
on the simulated PX4's ground-station link, which forwards it to the flight application."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable

from control.params import COMPANION_COMPONENT_ID

GCS_SYSTEM_ID = 255
RESENDS = 3
"""PARAM_SET is sent this many times 0.2 s apart (UDP; setting the same value again changes nothing)."""


class ParamAt:
    """Sets parameter ``name`` to ``value`` when ``now_s()`` (the application's clock) passes ``at_s``."""

    def __init__(self, gcs_port: int, at_s: float, name: str, value: float, now_s: Callable[[], float]) -> None:
        self.gcs_port, self.at_s, self.name, self.value, self.now_s = gcs_port, at_s, name, value, now_s
        self.sent_at_s: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sim-gcs", daemon=True)

    def start(self) -> ParamAt:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)

    def _run(self) -> None:
        os.environ["MAVLINK20"] = "1"
        from pymavlink import mavutil

        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.gcs_port}", source_system=GCS_SYSTEM_ID,
                                         source_component=190)
        try:
            sent = 0
            while not self._stop.is_set() and sent < RESENDS:
                gcs.recv_match(blocking=False)  # learn the vehicle's address from what it sends
                if self.now_s() >= self.at_s:
                    try:
                        gcs.mav.param_set_send(1, COMPANION_COMPONENT_ID, self.name.encode(), float(self.value),
                                               mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
                        sent += 1
                        if self.sent_at_s is None:
                            self.sent_at_s = self.now_s()
                    except OSError:  # not heard from the vehicle yet
                        pass
                    self._stop.wait(0.2)
                else:
                    time.sleep(0.02)
        finally:
            gcs.close()
