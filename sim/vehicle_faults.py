"""The simulated PX4's fault hooks (tests and ``flightstack vehicle`` flags), mixed into
:class:`sim.vehicle.SimPX4`, whose links, lock and commander they act on."""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import common as mavlink

from sim.vehicle_telemetry import GpsState

API = "api"
"""The offboard/API link's name (the vehicle's other link is the ground station's)."""


class FaultHooks:
    """Faults a test or ``flightstack vehicle`` can inject into :class:`sim.vehicle.SimPX4`."""

    def drop_api_link(self, duration_s: float) -> None:
        """The API link neither sends nor receives for ``duration_s`` (what arrives meanwhile is lost)."""
        self._links[API].drop(duration_s)

    def stall_telemetry(self, duration_s: float, keep_heartbeat: bool = True) -> float:
        """For ``duration_s`` on both links: stop every stream but HEARTBEAT (``keep_heartbeat``), or the
        reverse, only HEARTBEAT stops (a vehicle that looks disconnected while its telemetry flows).
        Command ACKs, PARAM_VALUEs and STATUSTEXTs still go out. Returns when it began (``time.monotonic()``,
        one clock for every process of the machine): nothing it stops is sent after that."""
        with self._lock:
            began = time.monotonic()
            self._stall_until = began + duration_s
            self._stall_keeps_heartbeat = keep_heartbeat
        return began

    def refuse_offboard(self, reason: str | None = "refused by fault hook") -> None:
        """Refuse every switch to offboard (None: accept again, by the usual rules)."""
        with self._lock:
            self._cmdr.offboard_refusal = reason

    def refuse_arming(self, reason: str | None) -> None:
        """Refuse arming with "Arming denied: <reason>" (None: arm by the usual checks)."""
        with self._lock:
            self._cmdr.arming_refusal = reason

    def degrade_gps(self, fix_type: int = mavlink.GPS_FIX_TYPE_NO_FIX, eph_m: float = 50.0,
                    satellites: int | None = None) -> None:
        """Set the GPS (GPS_FIX_TYPE_*); below a 3D fix arming is refused and SYS_STATUS reports GPS unhealthy.
        The estimate is not degraded with it."""
        with self._lock:
            sats = satellites if satellites is not None else (4 if fix_type < mavlink.GPS_FIX_TYPE_3D_FIX else 12)
            self._cmdr.gps = GpsState(fix_type=fix_type, satellites=sats, eph_m=eph_m, epv_m=1.5 * eph_m)
