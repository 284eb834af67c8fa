"""VehicleLink against a minimal autopilot written with pymavlink: connection errors, telemetry into the
snapshot, and a refusal carrying PX4's reason. The full flight is in test_link_sim.py (the simulated PX4)."""

import asyncio
import math
import socket
import threading
import time

import numpy as np
import pytest

from control.link import CommandRefused, FixType, LinkError, VehicleLink


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _TinyAutopilot(threading.Thread):
    """Heartbeat (Hold), LOCAL_POSITION_NED with a 0.5 m/s² northward acceleration, ATTITUDE, an RTK-fixed GPS;
    refuses arming the way PX4 does: a STATUSTEXT with the reason, then a TEMPORARILY_REJECTED ack."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.port, self.stop = port, threading.Event()

    def run(self):
        from pymavlink import mavutil

        mav = mavutil.mavlink
        m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.port}", source_system=1, source_component=1)
        t0 = time.monotonic()
        while not self.stop.is_set():
            t = time.monotonic() - t0
            ms = int(t * 1e3)
            m.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                 (4 << 16) | (3 << 24), mav.MAV_STATE_STANDBY)
            m.mav.local_position_ned_send(ms, 1.0, 2.0, -3.0, 0.5 * t, 0.0, 0.0)
            m.mav.attitude_send(ms, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
            m.mav.gps_raw_int_send(ms * 1000, 6, 473977420, 85455940, 488000, 70, 100, 0, 0, 14)
            while (msg := m.recv_match(blocking=False)) is not None:
                if msg.get_type() == "COMMAND_LONG" and msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
                    m.mav.statustext_send(mav.MAV_SEVERITY_CRITICAL, b"Arming denied: Preflight checks failed")
                    m.mav.command_ack_send(msg.command, mav.MAV_RESULT_TEMPORARILY_REJECTED)
            time.sleep(0.02)


@pytest.fixture
def autopilot():
    port = _free_udp_port()
    ap = _TinyAutopilot(port)
    ap.start()
    yield port
    ap.stop.set()
    ap.join(2.0)


def test_no_vehicle_names_the_address_and_close_is_idempotent():
    url = f"udpin://127.0.0.1:{_free_udp_port()}"

    async def main():
        link = VehicleLink()
        with pytest.raises(LinkError, match=f"no vehicle on {url} after 0.3 s"):
            await link.connect(url, timeout_s=0.3)
        await link.close()
        await link.close()
        with pytest.raises(LinkError, match="not connected"):
            await link.arm()

    asyncio.run(main())


def test_a_bad_url_is_a_link_error():
    async def main():
        with pytest.raises(LinkError, match="cannot open nonsense://x"):
            await VehicleLink().connect("nonsense://x", timeout_s=0.3)

    asyncio.run(main())


def test_telemetry_fills_the_snapshot_and_a_refusal_carries_px4s_reason(autopilot):
    async def main():
        link = VehicleLink()
        try:
            await link.connect(f"udpin://127.0.0.1:{autopilot}", timeout_s=5.0)
            s = await link.wait_for(lambda s: s.age_s("acc_stamp_s") < 1.0 and s.fix is FixType.RTK_FIXED
                                    and s.flight_mode == "HOLD", 5.0, "telemetry")
            await asyncio.sleep(0.5)  # let the acceleration filter settle
            s = link.snapshot()
            with pytest.raises(CommandRefused) as refused:
                await asyncio.wait_for(link.arm(), 10.0)
            return s, refused.value, len(link._tasks)
        finally:
            await link.close()
            assert link._tasks == []

    s, refused, n_tasks = asyncio.run(main())
    np.testing.assert_allclose(s.pos_ned_m, [1.0, 2.0, -3.0], atol=1e-6)
    assert s.yaw_rad == pytest.approx(0.5, abs=1e-3) and s.satellites == 14
    assert s.acc_ned_m_s2[0] == pytest.approx(0.5, abs=0.25) and abs(s.acc_ned_m_s2[1]) < 0.05
    assert 0.0 <= s.age_s("pos_stamp_s") < 1.0 and s.age_s("home_stamp_s") == math.inf
    assert not s.armed and n_tasks == 9
    assert refused.action == "arm" and refused.reason == "Arming denied: Preflight checks failed"
    assert "PX4: Arming denied" in str(refused)
